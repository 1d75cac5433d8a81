//! The replay's timeline (`#replay`, shown only when the frames are
//! replayed): scrub to a time, play or pause, change the speed; through
//! `PUT /api/v1/replay`, the stream showing where it is.

use crate::connection::request;
use leptos::prelude::*;
use protocol::{Snapshot, REPLAY_PATH};

fn put(body: serde_json::Value) {
    request("PUT", REPLAY_PATH, &body.to_string());
}

#[component]
pub fn ReplayPanel(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    let replay = move || snapshot.with(|s| s.as_ref().and_then(|s| s.replay.clone()));
    let seek = move |event: leptos::ev::Event| {
        if let Ok(s) = event_target_value(&event).parse::<f64>() {
            put(serde_json::json!({ "position_s": s }));
        }
    };
    let speed = move |event: leptos::ev::Event| {
        if let Ok(x) = event_target_value(&event).parse::<f64>() {
            put(serde_json::json!({ "speed": x }));
        }
    };
    let toggle = move |_| {
        if let Some(r) = replay() {
            put(serde_json::json!({ "playing": !r.playing }));
        }
    };
    view! {
        <Show when=move || replay().is_some()>
            <h2>"Replay " <span class="unit">"(s)"</span></h2>
            <div id="replay" class="replay-controls">
                <button id="replay-play" on:click=toggle>
                    {move || if replay().is_some_and(|r| r.playing) { "❚❚ pause" } else { "▶ play" }}
                </button>
                <input id="replay-timeline" type="range" min="0" step="0.1"
                    max=move || replay().map_or(0.0, |r| r.duration_s).to_string()
                    prop:value=move || replay().map_or(0.0, |r| r.position_s).to_string()
                    on:change=seek/>
                <span id="replay-position">
                    {move || replay().map(|r| format!("{:.1} / {:.1} s", r.position_s, r.duration_s)).unwrap_or_default()}
                </span>
                <select id="replay-speed" on:change=speed
                    prop:value=move || replay().map_or("1".into(), |r| format!("{}", r.speed))>
                    <option value="0.5">"×0.5"</option>
                    <option value="1">"×1"</option>
                    <option value="2">"×2"</option>
                    <option value="5">"×5"</option>
                </select>
            </div>
        </Show>
    }
}
