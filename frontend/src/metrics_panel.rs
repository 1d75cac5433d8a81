//! The running session's procedure metrics (`#metrics`): while a session
//! records, `GET /api/v1/sessions/{id}/metrics` every two seconds (the same
//! `estimators::metrics` as the CLI and the report), of the force rendered
//! in the hand against the reference.

use leptos::prelude::*;
use protocol::Snapshot;

/// How often the metrics are fetched while recording, ms.
const REFRESH_MS: u64 = 2000;

#[component]
pub fn MetricsPanel(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    let metrics = RwSignal::new(None::<serde_json::Value>);
    let recording = move || snapshot.with(|s| s.as_ref().and_then(|s| s.recording));
    set_interval(
        move || {
            if let Some(r) = recording() {
                leptos::task::spawn_local(async move {
                    let path = format!("/api/v1/sessions/{}/metrics", r.session_id);
                    if let Ok(m) = crate::connection::fetch_json("GET", &path, None).await {
                        metrics.set(Some(m));
                    }
                });
            }
        },
        std::time::Duration::from_millis(REFRESH_MS),
    );
    let value = move |name: &str, unit: &str| {
        metrics.with(|m| {
            m.as_ref()
                .and_then(|m| m["rendered"][name].as_f64())
                .map_or("—".to_string(), |v| {
                    if unit == "count" {
                        format!("{v:.0}")
                    } else {
                        format!("{v:.3} {unit}")
                    }
                })
        })
    };
    view! {
        <Show when=move || recording().is_some() || metrics.with(Option::is_some)>
            <h2>"Session metrics " <span class="unit">"(rendered force)"</span></h2>
            <dl class="readouts" id="metrics">
                <dt>"mean"</dt><dd id="metrics-mean">{move || value("mean", "N")}</dd>
                <dt>"maximum"</dt><dd>{move || value("max", "N")}</dd>
                <dt>"force impact (FIT)"</dt><dd>{move || value("fit", "N·s")}</dd>
                <dt>"major peaks"</dt><dd>{move || value("peaks", "count")}</dd>
                <dt>"MAE against the reference"</dt><dd id="metrics-mae">{move || value("mae", "N")}</dd>
            </dl>
        </Show>
    }
}
