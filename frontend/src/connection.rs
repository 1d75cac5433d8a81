//! The websocket link to `/api/v1/stream`, reconnecting with backoff.

use leptos::prelude::*;
use protocol::{ForceWindow, Snapshot, Topics, STREAM_PATH, STREAM_SCHEMA_VERSION};
use std::collections::VecDeque;
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use web_sys::{CloseEvent, MessageEvent, WebSocket};

/// Reconnect delays grow from this, doubling, up to [`MAX_BACKOFF_MS`].
const FIRST_BACKOFF_MS: i32 = 250;
const MAX_BACKOFF_MS: i32 = 4000;
/// Window of the client-side message-rate estimate, ms.
const RATE_WINDOW_MS: f64 = 2000.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    Connecting,
    Live,
    Reconnecting,
}

impl LinkState {
    pub fn css(self) -> &'static str {
        match self {
            LinkState::Connecting => "connecting",
            LinkState::Live => "live",
            LinkState::Reconnecting => "reconnecting",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            LinkState::Connecting => "connecting…",
            LinkState::Live => "live",
            LinkState::Reconnecting => "link lost, reconnecting…",
        }
    }
}

/// Reactive view of the link: state, newest snapshot, measured rate.
#[derive(Clone)]
pub struct Connection {
    pub state: RwSignal<LinkState>,
    pub snapshot: RwSignal<Option<Snapshot>>,
    /// Snapshots received per second over the last two seconds, Hz.
    pub rate_hz: RwSignal<f64>,
    /// The newest snapshot's images' capture to the browser's next paint,
    /// ms: the server's capture to publication plus the transit measured
    /// here (see [`Connection::transit_ms`]).
    pub capture_to_screen_ms: RwSignal<Option<f64>>,
    /// The smallest (browser clock less server clock) seen on this link,
    /// ms: the two clocks' offset plus the fastest transit.
    clock_offset_ms: StoredValue<Option<f64>>,
    arrivals_ms: StoredValue<VecDeque<f64>>,
    backoff_ms: StoredValue<i32>,
    /// The force window rebuilt from the stream's increments.
    forces: StoredValue<ForceWindow>,
}

impl Connection {
    /// Creates the signals and opens the socket.
    pub fn open() -> Connection {
        let connection = Connection {
            state: RwSignal::new(LinkState::Connecting),
            snapshot: RwSignal::new(None),
            rate_hz: RwSignal::new(0.0),
            capture_to_screen_ms: RwSignal::new(None),
            clock_offset_ms: StoredValue::new(None),
            arrivals_ms: StoredValue::new(VecDeque::new()),
            backoff_ms: StoredValue::new(FIRST_BACKOFF_MS),
            forces: StoredValue::new(ForceWindow::default()),
        };
        connection.connect();
        connection
    }

    fn connect(&self) {
        let url = stream_url();
        let socket = match WebSocket::new(&url) {
            Ok(socket) => socket,
            Err(e) => {
                web_sys::console::warn_2(&"cannot open the stream websocket".into(), &e);
                self.schedule_reconnect();
                return;
            }
        };
        let on_open = {
            let this = self.clone();
            Closure::<dyn FnMut()>::new(move || {
                this.state.set(LinkState::Live);
                this.backoff_ms.set_value(FIRST_BACKOFF_MS);
                // Another server, maybe: its clock starts again.
                this.clock_offset_ms.set_value(None);
            })
        };
        let on_message = {
            let this = self.clone();
            Closure::<dyn FnMut(MessageEvent)>::new(move |event: MessageEvent| {
                let Some(text) = event.data().as_string() else {
                    return;
                };
                match serde_json::from_str::<Snapshot>(&text) {
                    Ok(mut snapshot) if snapshot.schema == STREAM_SCHEMA_VERSION => {
                        this.note_arrival();
                        let published_s = snapshot.server_time_s;
                        let captured = snapshot.timing.map(|t| t.capture_to_publish_ms);
                        this.forces.update_value(|w| w.complete(&mut snapshot));
                        this.snapshot.set(Some(snapshot));
                        if let Some(captured) = captured {
                            this.note_screen_latency(published_s, captured);
                        }
                    }
                    Ok(snapshot) => web_sys::console::warn_1(
                        &format!(
                            "stream schema {} is not the console's {STREAM_SCHEMA_VERSION}: reload the page",
                            snapshot.schema
                        )
                        .into(),
                    ),
                    Err(e) => web_sys::console::warn_1(&format!("malformed snapshot: {e}").into()),
                }
            })
        };
        let on_close = {
            let this = self.clone();
            Closure::<dyn FnMut(CloseEvent)>::new(move |_event: CloseEvent| {
                this.state.set(LinkState::Reconnecting);
                this.schedule_reconnect();
            })
        };
        socket.set_onopen(Some(on_open.as_ref().unchecked_ref()));
        socket.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
        socket.set_onclose(Some(on_close.as_ref().unchecked_ref()));
        // The socket owns its handlers for the page's lifetime; a reconnect
        // makes a new socket with new handlers and the old ones never fire again.
        on_open.forget();
        on_message.forget();
        on_close.forget();
    }

    fn schedule_reconnect(&self) {
        let delay = self.backoff_ms.get_value();
        self.backoff_ms.set_value((delay * 2).min(MAX_BACKOFF_MS));
        let this = self.clone();
        let retry = Closure::once_into_js(move || this.connect());
        let scheduled = web_sys::window().map(|w| {
            w.set_timeout_with_callback_and_timeout_and_arguments_0(retry.unchecked_ref(), delay)
        });
        if !matches!(scheduled, Some(Ok(_))) {
            web_sys::console::warn_1(&"cannot schedule a reconnect".into());
        }
    }

    /// Publication (server clock `published_s`, s) to now, ms: the
    /// browser and server clocks are not synchronised, so their offset is
    /// taken as the smallest difference seen on this link (the fastest
    /// message's transit counts as none: on a lab network a fraction of a
    /// millisecond).
    fn transit_ms(&self, published_s: f64) -> Option<f64> {
        let difference = now_ms()? - published_s * 1e3;
        let offset = self
            .clock_offset_ms
            .get_value()
            .map_or(difference, |o| o.min(difference));
        self.clock_offset_ms.set_value(Some(offset));
        Some(difference - offset)
    }

    /// At the browser's next paint (the views drawn), the newest frame's
    /// capture to screen: `capture_to_publish_ms` plus the transit since.
    fn note_screen_latency(&self, published_s: f64, capture_to_publish_ms: f64) {
        let this = self.clone();
        let at_paint = Closure::once_into_js(move || {
            if let Some(transit) = this.transit_ms(published_s) {
                this.capture_to_screen_ms
                    .set(Some(capture_to_publish_ms + transit));
            }
        });
        if let Some(window) = web_sys::window() {
            let _ = window.request_animation_frame(at_paint.unchecked_ref());
        }
    }

    fn note_arrival(&self) {
        let Some(now) = now_ms() else { return };
        let mut rate = 0.0;
        self.arrivals_ms.update_value(|arrivals| {
            arrivals.push_back(now);
            while arrivals.front().is_some_and(|&t| now - t > RATE_WINDOW_MS) {
                arrivals.pop_front();
            }
            if let (Some(first), true) = (arrivals.front(), arrivals.len() >= 2) {
                if now > *first {
                    rate = (arrivals.len() - 1) as f64 / ((now - first) / 1000.0);
                }
            }
        });
        self.rate_hz.set(rate);
    }
}

fn now_ms() -> Option<f64> {
    Some(web_sys::window()?.performance()?.now())
}

/// A JSON POST to the server with the page's token, fire and forget: the
/// stream shows what it changed.
pub(crate) fn post(path: &str, body: &str) {
    request("POST", path, body);
}

/// A JSON request with `method` (POST, PUT) and the page's token, fire and
/// forget.
pub(crate) fn request(method: &str, path: &str, body: &str) {
    if let Some((window, init)) = request_init(method, Some(body)) {
        let _ = window.fetch_with_str_and_init(path, &init);
    }
}

/// A request with `method`, an optional JSON body and the page's token.
fn request_init(
    method: &str,
    body: Option<&str>,
) -> Option<(web_sys::Window, web_sys::RequestInit)> {
    let window = web_sys::window()?;
    let init = web_sys::RequestInit::new();
    init.set_method(method);
    let headers = js_sys::Object::new();
    if let Some(body) = body {
        init.set_body(&wasm_bindgen::JsValue::from_str(body));
        let _ = js_sys::Reflect::set(&headers, &"Content-Type".into(), &"application/json".into());
    }
    if let Some(token) = page_token() {
        let _ = js_sys::Reflect::set(
            &headers,
            &"Authorization".into(),
            &format!("Bearer {token}").into(),
        );
    }
    init.set_headers(&headers);
    Some((window, init))
}

/// A request whose answer matters: its JSON body, or the server's error
/// (`{"error"}`) or the failure, as one line.
pub(crate) async fn fetch_json(
    method: &str,
    path: &str,
    body: Option<&str>,
) -> Result<serde_json::Value, String> {
    use wasm_bindgen_futures::JsFuture;
    let (window, init) = request_init(method, body).ok_or("no window")?;
    let response = JsFuture::from(window.fetch_with_str_and_init(path, &init))
        .await
        .map_err(|_| format!("{method} {path}: no answer"))?;
    let response: web_sys::Response = response.dyn_into().map_err(|_| "not a response")?;
    let status = response.status();
    let text = match response.text() {
        Ok(promise) => JsFuture::from(promise)
            .await
            .ok()
            .and_then(|t| t.as_string()),
        Err(_) => None,
    }
    .unwrap_or_default();
    let json: Option<serde_json::Value> = serde_json::from_str(&text).ok();
    if !response.ok() {
        let reason = json
            .as_ref()
            .and_then(|j| j["error"].as_str().map(str::to_string))
            .unwrap_or_else(|| format!("HTTP {status}"));
        return Err(reason);
    }
    json.ok_or_else(|| format!("{method} {path}: not JSON"))
}

/// The API token the console was opened with (`http://host/?token=TOKEN`):
/// sent on the websocket and every request once the server has tokens.
pub(crate) fn page_token() -> Option<String> {
    let search = web_sys::window()?.location().search().ok()?;
    search
        .trim_start_matches('?')
        .split('&')
        .find_map(|pair| pair.strip_prefix("token="))
        .filter(|t| !t.is_empty())
        .map(str::to_string)
}

/// `ws://host/api/v1/stream` (or `wss://` behind TLS) for the page's host,
/// with the page's token.
fn stream_url() -> String {
    let location = web_sys::window().map(|w| w.location());
    let host = location
        .as_ref()
        .and_then(|l| l.host().ok())
        .unwrap_or_else(|| "127.0.0.1:8080".into());
    let secure = location
        .and_then(|l| l.protocol().ok())
        .is_some_and(|p| p == "https:");
    let token = page_token().map_or(String::new(), |t| format!("&token={t}"));
    // Every topic the console shows; the forces then come as increments.
    format!(
        "{}://{host}{STREAM_PATH}?topics={}{token}",
        if secure { "wss" } else { "ws" },
        Topics::all().to_query()
    )
}
