//! Alarms (`#alarms`): the rendered force above the operator's alarm limit
//! (`#alarm-limit`, N, kept in the browser), the force interlock holding
//! insertion (the force above its own limit), the rendered estimate held,
//! decaying or missing, and devices in fault; each shown until it clears,
//! and acknowledged by the operator (a recurrence alarms again). While one
//! is unacknowledged the console beeps every [`BEEP_EVERY_MS`] (`#alarm-sound`
//! mutes it).

use crate::format::newtons;
use leptos::prelude::*;
use protocol::{DeviceStatus, Snapshot};
use std::collections::BTreeSet;

/// The alarm limit until the operator sets one, N: below the thesis's 2 N
/// clinical range's top, so the warning comes before a vessel is at risk.
pub const DEFAULT_ALARM_LIMIT_N: f64 = 1.5;

/// How often an unacknowledged alarm beeps, ms.
const BEEP_EVERY_MS: u64 = 2000;

/// Where the browser keeps the operator's alarm limit and sound choice.
const LIMIT_KEY: &str = "cathsense.alarm_limit_n";
const SOUND_KEY: &str = "cathsense.alarm_sound";

/// What the browser keeps under `key`, if anything.
fn stored(key: &str) -> Option<String> {
    web_sys::window()?
        .local_storage()
        .ok()??
        .get_item(key)
        .ok()?
}

/// Keeps `value` under `key` in the browser (nothing if it keeps nothing).
fn store(key: &str, value: &str) {
    if let Some(storage) = web_sys::window().and_then(|w| w.local_storage().ok().flatten()) {
        let _ = storage.set_item(key, value);
    }
}

/// The alarm limit the operator set in this browser, else the default, N.
pub fn stored_limit_n() -> f64 {
    stored(LIMIT_KEY)
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|v| v.is_finite() && *v > 0.0)
        .unwrap_or(DEFAULT_ALARM_LIMIT_N)
}

/// A 150 ms, 880 Hz tone at a modest level (WebAudio; `context` made on the
/// first beep and kept). Nothing if the browser refuses audio.
fn beep(context: &mut Option<web_sys::AudioContext>) -> Option<()> {
    if context.is_none() {
        *context = web_sys::AudioContext::new().ok();
    }
    let ctx = context.as_ref()?;
    if ctx.state() == web_sys::AudioContextState::Suspended {
        let _ = ctx.resume();
    }
    let now = ctx.current_time();
    let tone = ctx.create_oscillator().ok()?;
    tone.set_type(web_sys::OscillatorType::Sine);
    tone.frequency().set_value(880.0);
    let level = ctx.create_gain().ok()?;
    level.gain().set_value_at_time(0.15, now).ok()?;
    level
        .gain()
        .linear_ramp_to_value_at_time(0.0, now + 0.15)
        .ok()?;
    tone.connect_with_audio_node(&level).ok()?;
    level.connect_with_audio_node(&ctx.destination()).ok()?;
    tone.start_with_when(now).ok()?;
    tone.stop_with_when(now + 0.16).ok()?;
    Some(())
}

/// The alarms a snapshot raises at the alarm limit `limit_n`: (key, text).
fn alarms(s: &Snapshot, limit_n: f64) -> Vec<(String, String)> {
    let mut out = Vec::new();
    if let Some(e) = s
        .estimate_status
        .as_ref()
        .filter(|e| e.insertion_force_n > limit_n)
    {
        out.push((
            "force".to_string(),
            format!(
                "force {} above the alarm limit {}",
                newtons(e.insertion_force_n),
                newtons(limit_n)
            ),
        ));
    }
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
pub fn AlarmsPanel(snapshot: RwSignal<Option<Snapshot>>, limit_n: RwSignal<f64>) -> impl IntoView {
    let acknowledged = RwSignal::new(BTreeSet::<String>::new());
    let current = Memo::new(move |_| {
        let limit = limit_n.get();
        snapshot.with(|s| s.as_ref().map(|s| alarms(s, limit)).unwrap_or_default())
    });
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
    let sound = RwSignal::new(stored(SOUND_KEY).is_none_or(|v| v != "off"));
    // Beeps issued so far (shown as data-beeps, for the tests).
    let beeps = RwSignal::new(0u64);
    let context = std::cell::RefCell::new(None);
    set_interval(
        move || {
            if sound.get_untracked()
                && unacknowledged() > 0
                && beep(&mut context.borrow_mut()).is_some()
            {
                beeps.update(|b| *b += 1);
            }
        },
        std::time::Duration::from_millis(BEEP_EVERY_MS),
    );
    let set_limit = move |event| {
        if let Ok(v) = event_target_value(&event).parse::<f64>() {
            if v.is_finite() && v > 0.0 {
                limit_n.set(v);
                store(LIMIT_KEY, &v.to_string());
            }
        }
    };
    let toggle_sound = move |_| {
        sound.update(|on| *on = !*on);
        store(SOUND_KEY, if sound.get_untracked() { "on" } else { "off" });
    };
    view! {
        <div class="alarm-settings">
            <label for="alarm-limit">"alarm above "</label>
            <input id="alarm-limit" type="number" min="0.1" max="10" step="0.1"
                prop:value=move || format!("{:.2}", limit_n.get()) on:change=set_limit/>
            <span class="unit">" N"</span>
            <label class="sound"><input id="alarm-sound" type="checkbox" prop:checked=move || sound.get() on:change=toggle_sound/>" sound"</label>
        </div>
        <div id="alarms" data-active=move || current.with(Vec::len) data-unacknowledged=unacknowledged data-beeps=move || beeps.get()>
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
