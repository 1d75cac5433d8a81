//! The patient robot: where it is and where it is going; in interactive mode
//! (`serve --rig interactive`) buttons (and the arrow keys, `shortcuts`) jog
//! it by the chosen steps through the REST API.

use crate::connection::post;
use leptos::prelude::*;
use protocol::{RobotTarget, Snapshot, ROBOT_RESUME_PATH, ROBOT_TARGET_PATH};

/// The insertion steps a press may take, mm (the default first).
const STEPS_MM: [f64; 4] = [5.0, 1.0, 2.0, 10.0];
/// The rotation steps, deg.
const STEPS_DEG: [f64; 3] = [30.0, 10.0, 90.0];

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
    let step_mm = RwSignal::new(STEPS_MM[0]);
    let step_deg = RwSignal::new(STEPS_DEG[0]);
    // `d_mm`, `d_deg`: -1, 0 or 1 steps.
    let jog = move |d_mm: f64, d_deg: f64| {
        if let Some(r) = robot() {
            send(RobotTarget {
                insertion_mm: r.target_insertion_mm + d_mm * step_mm.get_untracked(),
                rotation_deg: r.target_rotation_deg + d_deg * step_deg.get_untracked(),
            });
        }
    };
    let pick = |signal: RwSignal<f64>| {
        move |event| {
            if let Ok(v) = event_target_value(&event).parse::<f64>() {
                signal.set(v);
            }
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
                    <label>"step "
                        <select id="robot-step-mm" on:change=pick(step_mm)>
                            {STEPS_MM.iter().map(|mm| view! { <option value=mm.to_string()>{format!("{mm} mm")}</option> }).collect_view()}
                        </select>
                    </label>
                    <label>"turn "
                        <select id="robot-step-deg" on:change=pick(step_deg)>
                            {STEPS_DEG.iter().map(|deg| view! { <option value=deg.to_string()>{format!("{deg}°")}</option> }).collect_view()}
                        </select>
                    </label>
                    <button id="robot-retract" on:click=move |_| jog(-1.0, 0.0)>{move || format!("◀ retract {} mm", step_mm.get())}</button>
                    <button id="robot-insert" on:click=move |_| jog(1.0, 0.0)>{move || format!("insert {} mm ▶", step_mm.get())}</button>
                    <button id="robot-ccw" on:click=move |_| jog(0.0, -1.0)>{move || format!("⟲ {}°", step_deg.get())}</button>
                    <button id="robot-cw" on:click=move |_| jog(0.0, 1.0)>{move || format!("⟳ {}°", step_deg.get())}</button>
                    <button id="robot-resume" on:click=move |_| post(ROBOT_RESUME_PATH, "")>"resume insertion"</button>
                </div>
            </Show>
        </Show>
    }
}
