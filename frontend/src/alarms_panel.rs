//! Alarms (`#alarms`): the force interlock holding insertion (the force
//! above its limit), the rendered estimate held, decaying or missing, and
//! devices in fault; each shown until it clears, and acknowledged by the
//! operator (a recurrence alarms again).

use leptos::prelude::*;
use protocol::{DeviceStatus, Snapshot};
use std::collections::BTreeSet;

/// The alarms a snapshot raises: (key, text).
fn alarms(s: &Snapshot) -> Vec<(String, String)> {
    let mut out = Vec::new();
    if let Some(held) = s.robot.as_ref().and_then(|r| r.held.clone()) {
        out.push(("interlock".to_string(), format!("insertion held: {held}")));
    }
    if let Some(e) = &s.estimate_status {
        if e.state != "tracking" {
            out.push((
                "estimate".to_string(),
                format!(
                    "estimate {}{}",
                    e.state.replace('_', " "),
                    e.reason
                        .as_ref()
                        .map_or(String::new(), |r| format!(": {r}"))
                ),
            ));
        }
    }
    for d in &s.devices {
        if d.status == DeviceStatus::Fault {
            out.push((
                format!("device:{}", d.id),
                format!("{} in fault: {}", d.id, d.detail),
            ));
        }
    }
    out
}

#[component]
pub fn AlarmsPanel(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    let acknowledged = RwSignal::new(BTreeSet::<String>::new());
    let current = Memo::new(move |_| snapshot.with(|s| s.as_ref().map(alarms).unwrap_or_default()));
    // An alarm that clears is forgotten: when it comes back it alarms again.
    Effect::new(move |_| {
        let keys: BTreeSet<String> = current.with(|c| c.iter().map(|(k, _)| k.clone()).collect());
        acknowledged.update(|a| a.retain(|k| keys.contains(k)));
    });
    let acknowledge = move |_| {
        let keys: Vec<String> = current.with(|c| c.iter().map(|(k, _)| k.clone()).collect());
        acknowledged.update(|a| a.extend(keys));
    };
    let unacknowledged = move || {
        current.with(|c| acknowledged.with(|a| c.iter().filter(|(k, _)| !a.contains(k)).count()))
    };
    view! {
        <div id="alarms" data-active=move || current.with(Vec::len) data-unacknowledged=unacknowledged>
            <Show when=move || current.with(|c| !c.is_empty()) fallback=|| view! { <p class="muted">"no alarms"</p> }>
                <ul class="alarm-list">
                    <For each=move || current.get() key=|(k, t)| format!("{k}{t}") let:alarm>
                        <li class=move || if acknowledged.with(|a| a.contains(&alarm.0)) { "acknowledged" } else { "alarm" }>
                            {alarm.1.clone()}
                        </li>
                    </For>
                </ul>
                <button id="alarms-ack" on:click=acknowledge disabled=move || unacknowledged() == 0>"acknowledge"</button>
            </Show>
        </div>
    }
}
