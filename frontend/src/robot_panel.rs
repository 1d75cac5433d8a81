//! The patient robot: where it is and where it is going; in interactive mode
//! (`serve --rig interactive`) buttons jog it through the REST API.

use crate::connection::post;
use leptos::prelude::*;
use protocol::{RobotTarget, Snapshot, ROBOT_RESUME_PATH, ROBOT_TARGET_PATH};

/// Insertion and rotation steps of one button press.
const STEP_MM: f64 = 5.0;
const STEP_DEG: f64 = 30.0;

/// POSTs a new target; the stream shows the result, so the reply is not
/// awaited.
fn send(target: RobotTarget) {
    if let Ok(body) = serde_json::to_string(&target) {
        post(ROBOT_TARGET_PATH, &body);
    }
}

#[component]
pub fn RobotPanel(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    let robot = move || snapshot.with(|s| s.as_ref().and_then(|s| s.robot.clone()));
    let jog = move |d_mm: f64, d_deg: f64| {
        if let Some(r) = robot() {
            send(RobotTarget {
                insertion_mm: r.target_insertion_mm + d_mm,
                rotation_deg: r.target_rotation_deg + d_deg,
            });
        }
    };
    view! {
        <Show when=move || robot().is_some() fallback=|| view! { <p class="muted">"no robot"</p> }>
            <dl class="readouts" id="robot">
                <dt>"insertion (encoder)"</dt>
                <dd id="robot-insertion">{move || robot().map_or("—".into(), |r| format!("{:.2} mm → {:.1} mm", r.insertion_mm, r.target_insertion_mm))}</dd>
                <dt>"rotation (encoder)"</dt>
                <dd>{move || robot().map_or("—".into(), |r| format!("{:.1} deg → {:.1} deg", r.rotation_deg, r.target_rotation_deg))}</dd>
                <dt>"driven by"</dt>
                <dd>{move || robot().map_or("—", |r| if r.interactive { "this console" } else { "the scripted operator" })}</dd>
                <dt>"insertion interlock"</dt>
                <dd id="robot-held" class:alarm=move || robot().is_some_and(|r| r.held.is_some())>{move || robot().map_or("—".into(), |r| r.held.map_or("free".into(), |h| format!("held: {h}")))}</dd>
            </dl>
            <Show when=move || robot().is_some_and(|r| r.interactive)>
                <div class="robot-controls">
                    <button id="robot-retract" on:click=move |_| jog(-STEP_MM, 0.0)>"◀ retract 5 mm"</button>
                    <button id="robot-insert" on:click=move |_| jog(STEP_MM, 0.0)>"insert 5 mm ▶"</button>
                    <button id="robot-ccw" on:click=move |_| jog(0.0, -STEP_DEG)>"⟲ 30°"</button>
                    <button id="robot-cw" on:click=move |_| jog(0.0, STEP_DEG)>"⟳ 30°"</button>
                    <button id="robot-resume" on:click=move |_| post(ROBOT_RESUME_PATH, "")>"resume insertion"</button>
                </div>
            </Show>
        </Show>
    }
}
