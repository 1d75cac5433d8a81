//! Recording: start a session (optionally named), annotate it while it
//! records, stop it; through the sessions API, the stream showing the state.

use crate::connection::post;
use leptos::prelude::*;
use protocol::Snapshot;

/// Path of the sessions collection.
const SESSIONS_PATH: &str = "/api/v1/sessions";

/// The text of an input element, by id.
fn input_value(id: &str) -> String {
    use wasm_bindgen::JsCast;
    web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id(id))
        .and_then(|e| e.dyn_into::<web_sys::HtmlInputElement>().ok())
        .map(|input| {
            let value = input.value();
            input.set_value("");
            value
        })
        .unwrap_or_default()
}

#[component]
pub fn SessionPanel(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    let recording = move || snapshot.with(|s| s.as_ref().and_then(|s| s.recording));
    let start = move |_| {
        let name = input_value("session-name");
        let body = if name.trim().is_empty() {
            "{}".to_string()
        } else {
            serde_json::json!({ "name": name.trim() }).to_string()
        };
        post(SESSIONS_PATH, &body);
    };
    let annotate = move |_| {
        if let Some(r) = recording() {
            let label = input_value("session-label");
            if !label.trim().is_empty() {
                post(
                    &format!("{SESSIONS_PATH}/{}/events", r.session_id),
                    &serde_json::json!({ "label": label.trim() }).to_string(),
                );
            }
        }
    };
    let stop = move |_| {
        if let Some(r) = recording() {
            post(&format!("{SESSIONS_PATH}/{}/stop", r.session_id), "");
        }
    };
    view! {
        <div id="session">
            <p id="session-state" class:alarm=move || recording().is_some()>
                {move || recording().map_or("not recording".into(), |r| format!("recording session {} · {:.1} s", r.session_id, r.elapsed_s))}
            </p>
            <Show
                when=move || recording().is_some()
                fallback=move || view! {
                    <div class="session-controls">
                        <input id="session-name" placeholder="session name (optional)"/>
                        <button id="session-start" on:click=start>"● record"</button>
                    </div>
                }
            >
                <div class="session-controls">
                    <input id="session-label" placeholder="annotation"/>
                    <button id="session-annotate" on:click=annotate>"annotate"</button>
                    <button id="session-stop" on:click=stop>"■ stop"</button>
                </div>
            </Show>
        </div>
    }
}
