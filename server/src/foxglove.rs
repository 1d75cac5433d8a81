//! The live stream in the Foxglove WebSocket protocol (`foxglove.websocket.v1`,
//! also offered as `foxglove.sdk.v1`) at `/api/v1/foxglove`: `serverInfo`,
//! then `advertise` of the MCAP export's channels (`mcap_export::channels`:
//! the catheter as `foxglove.SceneUpdate`, the port transform, the forces,
//! the devices, events), then binary message data (opcode 1, the
//! subscription id as u32 and the log time in ns as u64, little-endian,
//! then the JSON message) for what each client subscribed to, from every
//! published snapshot. The API's roles apply as for `/api/v1/stream`.

use crate::mcap_export::{self, CATHETER_TOPIC, DEVICES_TOPIC, FORCES_TOPIC, TRANSFORMS_TOPIC};
use crate::pipeline::Published;
use axum::extract::ws::{Message, WebSocket};
use futures_util::{SinkExt, StreamExt};
use protocol::{ForceSource, Snapshot};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::sync::Arc;
use tokio::sync::watch;

/// The subprotocols the endpoint speaks, preferred first.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.websocket.v1", "foxglove.sdk.v1"];

/// Opcode of a binary message-data frame.
const MESSAGE_DATA: u8 = 1;

/// `serverInfo` and `advertise`, the first two messages of a connection.
fn hello() -> [String; 2] {
    let info = json!({
        "op": "serverInfo",
        "name": format!("cathsense {}", env!("CARGO_PKG_VERSION")),
        "capabilities": [],
        "metadata": {"units": "lengths m, forces N"},
        "sessionId": format!("{:.0}", crate::clock::now_unix_s() * 1e3),
    });
    let channels: Vec<Value> = mcap_export::channels()
        .into_iter()
        .enumerate()
        .map(|(k, (topic, schema))| {
            json!({
                "id": k + 1,
                "topic": topic,
                "encoding": "json",
                "schemaName": schema["title"],
                "schema": schema.to_string(),
                "schemaEncoding": "jsonschema",
            })
        })
        .collect();
    [
        info.to_string(),
        json!({"op": "advertise", "channels": channels}).to_string(),
    ]
}

/// The channel id of `topic` (its place in `mcap_export::TOPICS`, from 1).
fn channel_id(topic: &str) -> u64 {
    mcap_export::TOPICS
        .iter()
        .position(|t| *t == topic)
        .map_or(0, |k| k as u64 + 1)
}

/// The messages of one snapshot, by channel id.
fn messages(snapshot: &Snapshot, diameter_m: f64) -> Vec<(u64, Value)> {
    let stamp = mcap_export::stamp(crate::clock::now_unix_s());
    let mut out = Vec::new();
    let contacts: Vec<(nalgebra::Vector3<f64>, nalgebra::Vector3<f64>)> = snapshot
        .contacts
        .iter()
        .map(|c| (c.position_mm.into(), c.force_n.into()))
        .collect();
    if let Some(shape) = &snapshot.shape {
        out.push((
            channel_id(CATHETER_TOPIC),
            mcap_export::scene_update(&stamp, &shape.centerline_mm, &contacts, diameter_m),
        ));
        if let Some(tf) = mcap_export::port_transform(&stamp, &shape.centerline_mm) {
            out.push((channel_id(TRANSFORMS_TOPIC), tf));
        }
    }
    let newest = |source: ForceSource| {
        snapshot
            .forces
            .iter()
            .find(|s| s.source == source)
            .and_then(|s| s.samples.last().copied())
    };
    if let Some(status) = &snapshot.estimate_status {
        out.push((
            channel_id(FORCES_TOPIC),
            json!({
                "t_s": snapshot.server_time_s,
                "frame_insertion_force_n": status.frame_insertion_force_n,
                "rendered_insertion_force_n": status.insertion_force_n,
                "rendered_axial_force_n": newest(ForceSource::Estimate).map(|s| s.axial_force_n),
                "rendered_uncertainty_n": status.uncertainty_n,
                "rendered_state": status.state,
                "reference_insertion_force_n": newest(ForceSource::Reference).map(|s| s.insertion_force_n),
                "inserted_length_mm": snapshot.shape.as_ref().and_then(|s| s.inserted_length_mm),
            }),
        ));
    }
    if snapshot.robot.is_some() || snapshot.wrist.is_some() {
        out.push((
            channel_id(DEVICES_TOPIC),
            json!({"robot": snapshot.robot, "wrist": snapshot.wrist}),
        ));
    }
    out
}

/// One message-data frame.
fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(MESSAGE_DATA);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&log_time_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// A client's subscriptions (subscribe / unsubscribe), keyed by their id.
fn apply(text: &str, subscriptions: &mut BTreeMap<u32, u64>) -> Option<String> {
    let message: Value = serde_json::from_str(text).ok()?;
    match message["op"].as_str() {
        Some("subscribe") => {
            for s in message["subscriptions"].as_array()? {
                if let (Some(id), Some(channel)) = (s["id"].as_u64(), s["channelId"].as_u64()) {
                    subscriptions.insert(id as u32, channel);
                }
            }
            None
        }
        Some("unsubscribe") => {
            for id in message["subscriptionIds"].as_array()? {
                if let Some(id) = id.as_u64() {
                    subscriptions.remove(&(id as u32));
                }
            }
            None
        }
        Some(other) => Some(format!("op `{other}` is not supported by this server")),
        None => Some("a message without `op`".into()),
    }
}

/// Serves one Foxglove client until it leaves.
pub async fn serve_client(
    socket: WebSocket,
    mut snapshots: watch::Receiver<Arc<Published>>,
    diameter_m: f64,
) {
    let (mut sink, mut incoming) = socket.split();
    for text in hello() {
        if sink.send(Message::Text(text.into())).await.is_err() {
            return;
        }
    }
    let mut subscriptions: BTreeMap<u32, u64> = BTreeMap::new();
    loop {
        tokio::select! {
            changed = snapshots.changed() => {
                if changed.is_err() {
                    return;
                }
                let published = snapshots.borrow_and_update().clone();
                let Some(snapshot) = &published.snapshot else { continue };
                let log_time_ns = (crate::clock::now_unix_s() * 1e9) as u64;
                for (channel, message) in messages(snapshot, diameter_m) {
                    let payload = message.to_string();
                    for (&id, _) in subscriptions.iter().filter(|(_, c)| **c == channel) {
                        let frame = message_data(id, log_time_ns, payload.as_bytes());
                        if sink.send(Message::Binary(frame.into())).await.is_err() {
                            return;
                        }
                    }
                }
            }
            message = incoming.next() => match message {
                Some(Ok(Message::Text(text))) => {
                    if let Some(problem) = apply(&text, &mut subscriptions) {
                        let status = json!({"op": "status", "level": 1, "message": problem});
                        if sink.send(Message::Text(status.to_string().into())).await.is_err() {
                            return;
                        }
                    }
                }
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_data_frames_carry_the_subscription_and_time_little_endian() {
        let frame = message_data(7, 0x0102_0304_0506_0708, b"{}");
        assert_eq!(frame[0], 1);
        assert_eq!(&frame[1..5], &7u32.to_le_bytes());
        assert_eq!(&frame[5..13], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(&frame[13..], b"{}");
    }

    #[test]
    fn subscriptions_follow_subscribe_and_unsubscribe() {
        let mut subs = BTreeMap::new();
        assert_eq!(
            apply(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":1},{"id":4,"channelId":3}]}"#,
                &mut subs
            ),
            None
        );
        assert_eq!(subs.get(&4), Some(&3));
        apply(r#"{"op":"unsubscribe","subscriptionIds":[0]}"#, &mut subs);
        assert_eq!(subs.len(), 1);
        assert!(apply(r#"{"op":"getParameters"}"#, &mut subs).is_some());
    }

    #[test]
    fn every_channel_is_advertised_with_its_schema() {
        let [_, advertise] = hello();
        let advertise: Value = serde_json::from_str(&advertise).unwrap();
        let channels = advertise["channels"].as_array().unwrap();
        assert_eq!(channels.len(), mcap_export::channels().len());
        assert_eq!(channels[0]["schemaName"], "foxglove.SceneUpdate");
        assert_eq!(channel_id(FORCES_TOPIC), 3);
        for c in channels {
            serde_json::from_str::<Value>(c["schema"].as_str().unwrap()).unwrap();
        }
    }
}
