//! A small Chrome DevTools Protocol client: launches real headless Chromium,
//! attaches to a page over one websocket (flattened sessions), sends
//! commands and records the page's console and exception events.

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc as tmpsc, oneshot};
use tokio_tungstenite::tungstenite::Message;

type Pending = Arc<Mutex<HashMap<u64, oneshot::Sender<Value>>>>;

/// The Chromium executable: `CHROMIUM` if set, else Debian's /usr/bin/chromium.
pub fn chromium_path() -> PathBuf {
    let path = std::env::var_os("CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    assert!(
        path.is_file(),
        "{} not found: run scripts/setup (it installs Debian's chromium) or set CHROMIUM",
        path.display()
    );
    path
}

/// A headless Chromium process and its DevTools connection; killed on drop.
pub struct Browser {
    child: Child,
    _profile: tempfile::TempDir,
    connection: Arc<Connection>,
}

struct Connection {
    outgoing: tmpsc::UnboundedSender<Message>,
    pending: Pending,
    events: Arc<Mutex<Vec<Value>>>,
    next_id: AtomicU64,
}

impl Connection {
    async fn call(
        &self,
        session: Option<&str>,
        method: &str,
        params: Value,
    ) -> Result<Value, String> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let mut message = json!({"id": id, "method": method, "params": params});
        if let Some(session) = session {
            message["sessionId"] = json!(session);
        }
        let (tx, rx) = oneshot::channel();
        self.pending.lock().unwrap().insert(id, tx);
        self.outgoing
            .send(Message::Text(message.to_string().into()))
            .map_err(|_| "devtools connection closed")?;
        let reply = tokio::time::timeout(Duration::from_secs(30), rx)
            .await
            .map_err(|_| format!("{method}: no reply within 30 s"))?
            .map_err(|_| format!("{method}: connection closed"))?;
        match reply.get("error") {
            Some(error) => Err(format!("{method}: {error}")),
            None => Ok(reply.get("result").cloned().unwrap_or(Value::Null)),
        }
    }
}

impl Browser {
    /// Launches headless Chromium with a fresh profile, flags suited to a
    /// root user on a machine without a GPU or outside network.
    pub async fn launch(log_name: &str) -> Browser {
        let profile = tempfile::tempdir().expect("chromium profile dir");
        let mut child = Command::new(chromium_path())
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--disable-quic",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-extensions",
                "--window-size=1400,900",
                // The console's alarm beeps without a click first (an
                // operator's browser has had one: the login, a button).
                "--autoplay-policy=no-user-gesture-required",
                "--remote-debugging-port=0",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn chromium");
        let stderr = child.stderr.take().expect("piped stderr");
        let log_path = crate::artifacts_dir().join(format!("{log_name}.chromium.log"));
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut log = std::fs::File::create(log_path).ok();
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("DevTools listening on ") {
                    let _ = tx.send(url.trim().to_string());
                }
                if let Some(log) = log.as_mut() {
                    let _ = writeln!(log, "{line}");
                }
            }
        });
        let Ok(ws_url) = rx.recv_timeout(Duration::from_secs(30)) else {
            let _ = child.kill();
            panic!("chromium did not open its DevTools port within 30 s; see e2e/artifacts/{log_name}.chromium.log");
        };
        let (socket, _) = tokio_tungstenite::connect_async(ws_url.as_str())
            .await
            .expect("connect to chromium devtools");
        let (mut sink, mut stream) = socket.split();
        let (outgoing, mut outgoing_rx) = tmpsc::unbounded_channel::<Message>();
        tokio::spawn(async move {
            while let Some(message) = outgoing_rx.recv().await {
                if sink.send(message).await.is_err() {
                    break;
                }
            }
        });
        let pending: Pending = Arc::default();
        let events: Arc<Mutex<Vec<Value>>> = Arc::default();
        {
            let pending = pending.clone();
            let events = events.clone();
            tokio::spawn(async move {
                while let Some(Ok(message)) = stream.next().await {
                    let Message::Text(text) = message else {
                        continue;
                    };
                    let Ok(value) = serde_json::from_str::<Value>(&text) else {
                        continue;
                    };
                    if let Some(id) = value.get("id").and_then(Value::as_u64) {
                        if let Some(reply) = pending.lock().unwrap().remove(&id) {
                            let _ = reply.send(value);
                        }
                    } else {
                        events.lock().unwrap().push(value);
                    }
                }
            });
        }
        let connection = Arc::new(Connection {
            outgoing,
            pending,
            events,
            next_id: AtomicU64::new(1),
        });
        Browser {
            child,
            _profile: profile,
            connection,
        }
    }

    /// Opens a new tab with console, log and page events enabled.
    pub async fn new_page(&self) -> Page {
        let target = self
            .connection
            .call(None, "Target.createTarget", json!({"url": "about:blank"}))
            .await
            .unwrap();
        let target_id = target["targetId"].as_str().expect("targetId").to_string();
        let attached = self
            .connection
            .call(
                None,
                "Target.attachToTarget",
                json!({"targetId": target_id, "flatten": true}),
            )
            .await
            .unwrap();
        let session_id = attached["sessionId"]
            .as_str()
            .expect("sessionId")
            .to_string();
        let page = Page {
            connection: self.connection.clone(),
            session_id,
        };
        for domain in ["Runtime.enable", "Log.enable", "Page.enable"] {
            page.call(domain, json!({})).await.unwrap();
        }
        page
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One attached tab.
pub struct Page {
    connection: Arc<Connection>,
    session_id: String,
}

impl Page {
    pub async fn call(&self, method: &str, params: Value) -> Result<Value, String> {
        self.connection
            .call(Some(&self.session_id), method, params)
            .await
    }

    pub async fn navigate(&self, url: &str) {
        let result = self
            .call("Page.navigate", json!({"url": url}))
            .await
            .unwrap();
        assert!(
            result.get("errorText").is_none(),
            "navigation to {url} failed: {result}"
        );
    }

    /// Evaluates a JavaScript expression (promises awaited) and returns its
    /// value; a thrown exception is an error.
    pub async fn eval(&self, expression: &str) -> Result<Value, String> {
        let result = self
            .call(
                "Runtime.evaluate",
                json!({"expression": expression, "returnByValue": true, "awaitPromise": true}),
            )
            .await?;
        if let Some(exception) = result.get("exceptionDetails") {
            return Err(format!("`{expression}` threw: {exception}"));
        }
        Ok(result["result"]
            .get("value")
            .cloned()
            .unwrap_or(Value::Null))
    }

    /// Polls `expression` every 100 ms until it is truthy; returns its value.
    pub async fn wait_for(&self, expression: &str, timeout: Duration) -> Value {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let value = self.eval(expression).await.unwrap_or(Value::Null);
            let truthy = match &value {
                Value::Null => false,
                Value::Bool(b) => *b,
                Value::Number(n) => n.as_f64() != Some(0.0),
                Value::String(s) => !s.is_empty(),
                _ => true,
            };
            if truthy {
                return value;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "`{expression}` not truthy within {timeout:?}; console: {:?}",
                self.console_problems()
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Left-button drag from one point to another, in CSS pixels.
    pub async fn drag(&self, from: (f64, f64), to: (f64, f64)) {
        let steps = 8;
        self.mouse("mousePressed", from, 1).await;
        for k in 1..=steps {
            let f = k as f64 / steps as f64;
            self.mouse(
                "mouseMoved",
                (from.0 + (to.0 - from.0) * f, from.1 + (to.1 - from.1) * f),
                1,
            )
            .await;
        }
        self.mouse("mouseReleased", to, 1).await;
    }

    /// A mouse-wheel turn at a point; positive `delta_y` scrolls down.
    pub async fn wheel(&self, at: (f64, f64), delta_y: f64) {
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": "mouseWheel", "x": at.0, "y": at.1, "deltaX": 0, "deltaY": delta_y}),
        )
        .await
        .unwrap();
    }

    async fn mouse(&self, kind: &str, at: (f64, f64), buttons: u32) {
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": at.0, "y": at.1, "button": "left", "buttons": buttons, "clickCount": 1}),
        )
        .await
        .unwrap();
    }

    /// Emulates a screen of `width` x `height` CSS pixels (the console is
    /// checked at 1920x1080 and 1366x768), then lets the page lay out.
    pub async fn set_size(&self, width: u32, height: u32) {
        self.call(
            "Emulation.setDeviceMetricsOverride",
            json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}),
        )
        .await
        .unwrap();
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    }

    /// A PNG of the viewport.
    pub async fn screenshot_png(&self) -> Vec<u8> {
        use base64::Engine;
        let shot = self
            .call("Page.captureScreenshot", json!({"format": "png"}))
            .await
            .unwrap();
        base64::engine::general_purpose::STANDARD
            .decode(shot["data"].as_str().expect("screenshot data"))
            .unwrap()
    }

    /// Console errors and warnings, uncaught exceptions and error-level log
    /// entries this page has produced so far, as text.
    pub fn console_problems(&self) -> Vec<String> {
        let events = self.connection.events.lock().unwrap();
        events
            .iter()
            .filter(|e| {
                e.get("sessionId").and_then(Value::as_str) == Some(self.session_id.as_str())
            })
            .filter_map(|e| {
                let params = &e["params"];
                match e["method"].as_str()? {
                    "Runtime.consoleAPICalled" => {
                        let kind = params["type"].as_str()?;
                        matches!(kind, "error" | "warning" | "assert")
                            .then(|| format!("console.{kind}: {}", params["args"]))
                    }
                    "Runtime.exceptionThrown" => {
                        Some(format!("exception: {}", params["exceptionDetails"]))
                    }
                    "Log.entryAdded" => (params["entry"]["level"].as_str()? == "error")
                        .then(|| format!("log: {}", params["entry"])),
                    _ => None,
                }
            })
            .collect()
    }
}
