//! The CathSense console: a leptos client-side-rendered app compiled to
//! wasm32. It connects to `/api/v1/stream`, keeps the newest
//! [`protocol::Snapshot`] in a signal and renders it: connection state, a 3D
//! view of the centerline and the vessels (orbit and zoom), a scrolling
//! insertion-force plot, the camera previews and the side panels (alarms,
//! estimator, session, robot, devices).
//!
//! wasm constraints: no threads, no blocking; everything is driven by browser
//! events (websocket messages, mouse, timers). Drawing uses the 2D canvas
//! (no WebGL), so it runs in headless Chromium without a GPU.

mod alarms_panel;
mod cameras_panel;
mod connection;
mod devices_panel;
mod estimator_panel;
mod force_plot;
mod format;
mod metrics_panel;
mod replay_panel;
mod robot_panel;
mod session_panel;
mod shape_view;
mod shortcuts;

use connection::{Connection, LinkState};
use leptos::prelude::*;
use protocol::Snapshot;
use wasm_bindgen::prelude::*;

#[wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
    leptos::mount::mount_to_body(App);
}

#[component]
fn App() -> impl IntoView {
    let connection = Connection::open();
    let snapshot = connection.snapshot;
    let alarm_limit_n = RwSignal::new(alarms_panel::stored_limit_n());
    shortcuts::install();
    view! {
        <header class="topbar">
            <h1>"CathSense"</h1>
            <span class="subtitle">"image-based catheter force console"</span>
            <LinkBadge connection=connection.clone()/>
            <CatheterBadge snapshot/>
        </header>
        <main class="layout">
            <section class="panel shape-panel">
                <h2>"Catheter shape " <span class="unit">"(world frame, mm)"</span></h2>
                <shape_view::ShapeView snapshot/>
            </section>
            <section class="panel side">
                <h2>"Alarms"</h2>
                <alarms_panel::AlarmsPanel snapshot limit_n=alarm_limit_n/>
                <h2>"Estimator"</h2>
                <estimator_panel::EstimatorPanel/>
                <h2>"Live values"</h2>
                <Readouts snapshot/>
                <replay_panel::ReplayPanel snapshot/>
                <h2>"Session"</h2>
                <session_panel::SessionPanel snapshot/>
                <metrics_panel::MetricsPanel snapshot/>
                <h2>"Patient robot"</h2>
                <robot_panel::RobotPanel snapshot/>
                <h2>"Devices"</h2>
                <devices_panel::DevicesPanel snapshot/>
                <h2>"Keyboard"</h2>
                <dl class="readouts shortcuts" id="shortcuts">
                    {shortcuts::SHORTCUTS.iter().map(|(key, what)| view! {
                        <dt><kbd>{*key}</kbd></dt><dd>{*what}</dd>
                    }).collect_view()}
                </dl>
            </section>
            <section class="panel plot-panel">
                <h2>"Insertion force " <span class="unit">"(N over s)"</span></h2>
                <force_plot::ForcePlot snapshot alarm_limit_n/>
            </section>
            <section class="panel cameras-panel">
                <h2>"Cameras " <span class="unit">"(previews, segmentation in green)"</span></h2>
                <cameras_panel::CamerasPanel snapshot/>
            </section>
        </main>
    }
}

#[component]
fn LinkBadge(connection: Connection) -> impl IntoView {
    let state = connection.state;
    let rate = connection.rate_hz;
    let screen_ms = connection.capture_to_screen_ms;
    let snapshot = connection.snapshot;
    // Not live: a recorded session or a frames file, replayed.
    let replay = move || snapshot.with(|s| s.as_ref().and_then(|s| s.replay.clone()));
    view! {
        <span id="conn-state" class=move || format!("badge link-{}", state.get().css()) data-state=move || state.get().css()>
            {move || state.get().label()}
        </span>
        <span id="replay-badge" class="badge replay" class:absent=move || replay().is_none()
            title=move || replay().map(|r| format!("replaying {}", r.source)).unwrap_or_default()>
            {move || replay().map(|r| format!(
                "replay {:.1} / {:.1} s · ×{:.1}{}",
                r.position_s,
                r.duration_s,
                r.speed,
                if r.playing { "" } else { " · paused" }
            )).unwrap_or_default()}
        </span>
        <span class="link-stats" id="link-stats">
            {move || match state.get() {
                LinkState::Live => format!(
                    "{:.1} Hz · seq {}{}{}",
                    rate.get(),
                    snapshot.with(|s| s.as_ref().map_or(0, |s| s.seq)),
                    screen_ms.get().map_or(String::new(), |ms| format!(" · capture→screen {ms:.0} ms")),
                    snapshot.with(|s| s.as_ref().and_then(|s| s.timing).map_or(String::new(), |t| format!(
                        " (publish {:.0}, fit {:.1}, estimate {:.1})",
                        t.capture_to_publish_ms, t.fit_ms, t.estimate_ms
                    )))
                ),
                _ => String::new(),
            }}
        </span>
    }
}

#[component]
fn CatheterBadge(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    view! {
        <span class="catheter" id="catheter-badge">
            {move || snapshot.with(|s| s.as_ref().map(|s| {
                let c = &s.catheter;
                format!(
                    "catheter {} · OD {:.2} mm · EI {:.1} N·mm²{}",
                    c.id,
                    c.outer_diameter_mm,
                    c.bending_stiffness_nmm2,
                    if c.stiffness_rel_uncertainty > 0.0 {
                        format!(" ± {:.1} %", c.stiffness_rel_uncertainty * 100.0)
                    } else {
                        String::new()
                    }
                )
            }).unwrap_or_default())}
        </span>
    }
}

#[component]
fn Readouts(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    // The newest sample of the series of this source: the estimate is
    // whichever estimator the server runs now (balance, icord or ifem; an
    // earlier method's series stays in the window until it ages out), the
    // reference the sensor's series.
    let latest = move |source: protocol::ForceSource| {
        snapshot.with(|s| {
            s.as_ref()?
                .forces
                .iter()
                .filter(|series| series.source == source)
                .filter_map(|series| series.samples.last().copied())
                .max_by(|a, b| a.t_s.total_cmp(&b.t_s))
        })
    };
    let shape = move |f: fn(&protocol::ShapeSnapshot) -> String| {
        snapshot.with(|s| {
            s.as_ref()
                .and_then(|s| s.shape.as_ref())
                .map(f)
                .unwrap_or_else(|| "—".into())
        })
    };
    view! {
        <dl class="readouts">
            <dt>"insertion force (estimate)"</dt>
            <dd id="readout-force">{move || latest(protocol::ForceSource::Estimate).map_or("—".into(), |f| format::newtons(f.insertion_force_n))}</dd>
            <dt>"axial force (estimate)"</dt>
            <dd>{move || latest(protocol::ForceSource::Estimate).map_or("—".into(), |f| format::newtons(f.axial_force_n))}</dd>
            <dt>"rendered force"</dt>
            <dd id="readout-output" class:alarm=move || snapshot.with(|s| s.as_ref().and_then(|s| s.estimate_status.as_ref()).is_some_and(|e| e.state != "tracking"))>
                {move || snapshot.with(|s| s.as_ref().and_then(|s| s.estimate_status.as_ref()).map_or("—".into(), |e| {
                    let value = format!("{} ± {}", format::newtons(e.insertion_force_n), format::newtons(e.uncertainty_n));
                    match (&e.reason, e.state.as_str()) {
                        (_, "tracking") => value,
                        (Some(reason), state) => format!("{value} · {} ({reason})", state.replace('_', " ")),
                        (None, state) => format!("{value} · {}", state.replace('_', " ")),
                    }
                }))}
            </dd>
            <dt>"insertion force (reference)"</dt>
            <dd id="readout-reference">{move || latest(protocol::ForceSource::Reference).map_or("—".into(), |f| format::newtons(f.insertion_force_n))}</dd>
            <dt>"inserted length"</dt>
            <dd>{move || shape(|s| s.inserted_length_mm.map_or("—".into(), |l| format!("{l:.1} mm")))}</dd>
            <dt>"frame time"</dt>
            <dd>{move || shape(|s| format!("{:.3} s", s.frame_time_s))}</dd>
                        <dt>"centerline points"</dt>
            <dd>{move || shape(|s| format!("{}", s.centerline_mm.len()))}</dd>
            <dt>"shape fit"</dt>
            <dd id="readout-fit">{move || shape(|s| match (&s.fit, &s.fit_error) {
                (Some(f), _) => format!("{} · {:.2} ms", shape_view::fit_label(f), f.fit_ms),
                (None, Some(e)) => format!("failed: {e}"),
                (None, None) => "—".into(),
            })}</dd>
            <dt>"fitted length"</dt>
            <dd>{move || shape(|s| s.fit.as_ref().map_or("—".into(), |f| match f.length_error {
                Some(e) => format!("{:.1} mm ({:+.1} %)", f.length_mm, 100.0 * e),
                None => format!("{:.1} mm", f.length_mm),
            }))}</dd>
            <dt>"fit residual"</dt>
            <dd>{move || shape(|s| s.fit.as_ref().map_or("—".into(), |f| format!("{:.2} mm RMS", f.residual_rms_mm)))}</dd>
            <dt>"max curvature"</dt>
            <dd id="readout-curvature">{move || shape(|s| s.fit.as_ref().map_or("—".into(), |f| {
                let k = f.curvature_per_mm.iter().copied().fold(0.0, f64::max);
                if k > 0.0 { format!("{k:.4} 1/mm (R {:.0} mm)", 1.0 / k) } else { "0 1/mm".into() }
            }))}</dd>
            <dt>"wrist rotation"</dt>
            <dd id="readout-wrist">{move || snapshot.with(|s| s.as_ref().and_then(|s| s.wrist).map_or("—".into(), |w| {
                let state = if !w.valid { " (unobservable)" } else if w.grasp { " · grasped" } else { " · released" };
                format!("{:.1} deg{state}", w.angle_deg)
            }))}</dd>
            <dt>"robot rotation"</dt>
            <dd>{move || snapshot.with(|s| s.as_ref().and_then(|s| s.wrist).map_or("—".into(), |w| format!("{:+.1} deg", w.increment_deg)))}</dd>
            <dt>"server time"</dt>
            <dd>{move || snapshot.with(|s| s.as_ref().map_or("—".into(), |s| format!("{:.1} s", s.server_time_s)))}</dd>
        </dl>
    }
}
