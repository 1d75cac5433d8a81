//! The devices panel: every plugin the server runs, with its health.

use leptos::prelude::*;
use protocol::{DeviceKind, DeviceStatus, Snapshot};

fn kind_label(kind: DeviceKind) -> &'static str {
    match kind {
        DeviceKind::ShapeSensor => "shape sensor",
        DeviceKind::ForceSensor => "force sensor",
        DeviceKind::WristSensor => "wrist sensor",
        DeviceKind::HapticBrake => "haptic brake",
        DeviceKind::PatientRobot => "patient robot",
    }
}

fn status_label(status: DeviceStatus) -> &'static str {
    match status {
        DeviceStatus::Connecting => "connecting",
        DeviceStatus::Connected => "connected",
        DeviceStatus::Disconnected => "disconnected",
        DeviceStatus::Fault => "fault",
    }
}

#[component]
pub fn DevicesPanel(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    view! {
        <table class="devices" id="devices">
            <thead>
                <tr>
                    <th>"device"</th>
                    <th>"status"</th>
                    <th class="num">"rate"</th>
                    <th class="num">"age"</th>
                    <th class="num">"samples"</th>
                    <th class="num">"errors"</th>
                </tr>
            </thead>
            <tbody>
                {move || snapshot.with(|s| {
                    s.as_ref().map(|s| s.devices.clone()).unwrap_or_default().into_iter().map(|d| {
                        let status = status_label(d.status);
                        view! {
                            <tr data-device=d.id.clone() title=d.name.clone()>
                                <td>
                                    <div class="device-id">{d.id.clone()}</div>
                                    <div class="device-kind">{kind_label(d.kind)}</div>
                                </td>
                                <td>
                                    <span class=format!("badge status-{status}")>{status}</span>
                                    <div class="device-detail">{d.detail.clone()}</div>
                                </td>
                                <td class="num">{d.sample_rate_hz.map_or("—".into(), |r| format!("{r:.1} Hz"))}</td>
                                <td class="num">{d.last_sample_age_ms.map_or("—".into(), |a| format!("{a:.0} ms"))}</td>
                                <td class="num">{d.sample_count}</td>
                                <td class="num">{d.error_count}</td>
                            </tr>
                        }
                    }).collect_view()
                })}
            </tbody>
        </table>
    }
}
