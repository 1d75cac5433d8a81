//! A recorded session as an MCAP file that opens in Foxglove: the catheter
//! as `foxglove.SceneUpdate` (the centerline a line strip at the catheter's
//! diameter, the contact forces arrows), the world-to-port transform as
//! `foxglove.FrameTransforms`, the forces as flat numbers the Plot panel
//! reads, the devices and the annotations; every channel JSON-encoded with
//! a JSON Schema. Lengths in metres, as Foxglove expects; forces in N.

use crate::store::sessions::FrameRow;
use nalgebra::{UnitQuaternion, Vector3};
use protocol::SessionDetail;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::{Cursor, Seek, Write};

/// Topics of the export (the Foxglove WebSocket stream uses the same).
pub const CATHETER_TOPIC: &str = "/catheter";
pub const TRANSFORMS_TOPIC: &str = "/tf";
pub const FORCES_TOPIC: &str = "/forces";
pub const DEVICES_TOPIC: &str = "/devices";
pub const EVENTS_TOPIC: &str = "/events";

/// Arrow length per newton of contact force, m/N (10 mm per N).
const ARROW_M_PER_N: f64 = 0.01;

const MM: f64 = 1e-3;

fn time(unix_s: f64) -> Value {
    let ns = (unix_s.max(0.0) * 1e9).round() as u64;
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn xyz(v: &Vector3<f64>) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

fn quaternion(q: &UnitQuaternion<f64>) -> Value {
    json!({"x": q.i, "y": q.j, "z": q.k, "w": q.w})
}

/// The rotation taking +x to `direction` (identity for a zero vector).
pub fn x_to(direction: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), direction).unwrap_or_else(|| {
        if direction.x < 0.0 {
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
        } else {
            UnitQuaternion::identity()
        }
    })
}

/// JSON Schemas of the channels, in this project's words: the fields this
/// export writes, under the names Foxglove's panels recognise.
mod schema {
    use serde_json::{json, Value};

    fn number() -> Value {
        json!({"type": "number"})
    }

    fn object(properties: Value) -> Value {
        let required: Vec<String> = properties
            .as_object()
            .map(|m| m.keys().cloned().collect())
            .unwrap_or_default();
        json!({"type": "object", "properties": properties, "required": required})
    }

    pub fn time() -> Value {
        object(
            json!({"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}),
        )
    }

    pub fn vector3() -> Value {
        object(json!({"x": number(), "y": number(), "z": number()}))
    }

    fn quaternion() -> Value {
        object(json!({"x": number(), "y": number(), "z": number(), "w": number()}))
    }

    fn color() -> Value {
        object(json!({"r": number(), "g": number(), "b": number(), "a": number()}))
    }

    fn pose() -> Value {
        object(json!({"position": vector3(), "orientation": quaternion()}))
    }

    fn array(items: Value) -> Value {
        json!({"type": "array", "items": items})
    }

    pub fn scene_update() -> Value {
        let line = object(json!({
            "type": {"type": "integer", "description": "0: a line strip"},
            "pose": pose(),
            "thickness": number(),
            "scale_invariant": {"type": "boolean"},
            "points": array(vector3()),
            "color": color(),
            "colors": array(color()),
            "indices": array(json!({"type": "integer", "minimum": 0})),
        }));
        let arrow = object(json!({
            "pose": pose(),
            "shaft_length": number(),
            "shaft_diameter": number(),
            "head_length": number(),
            "head_diameter": number(),
            "color": color(),
        }));
        let entity = object(json!({
            "timestamp": time(),
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": time(),
            "frame_locked": {"type": "boolean"},
            "metadata": array(object(json!({"key": {"type": "string"}, "value": {"type": "string"}}))),
            "arrows": array(arrow),
            "cubes": array(json!({"type": "object"})),
            "spheres": array(json!({"type": "object"})),
            "cylinders": array(json!({"type": "object"})),
            "lines": array(line),
            "triangles": array(json!({"type": "object"})),
            "texts": array(json!({"type": "object"})),
            "models": array(json!({"type": "object"})),
        }));
        let mut s = object(
            json!({"deletions": array(json!({"type": "object"})), "entities": array(entity)}),
        );
        s["title"] = json!("foxglove.SceneUpdate");
        s["description"] = json!("The catheter: its centerline and its contact forces, m and N");
        s
    }

    pub fn frame_transforms() -> Value {
        let transform = object(json!({
            "timestamp": time(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vector3(),
            "rotation": quaternion(),
        }));
        let mut s = object(json!({"transforms": array(transform)}));
        s["title"] = json!("foxglove.FrameTransforms");
        s
    }

    pub fn forces() -> Value {
        let optional = json!({"type": ["number", "null"]});
        let mut s = json!({
            "title": "cathsense.Forces",
            "description": "One frame's forces, N: its own estimate, what the hand felt (the safe output) with its 1-sigma, and the reference sensor's",
            "type": "object",
            "properties": {
                "t_s": number(),
                "frame_insertion_force_n": optional,
                "rendered_insertion_force_n": number(),
                "rendered_axial_force_n": number(),
                "rendered_uncertainty_n": number(),
                "rendered_state": {"type": "string"},
                "reference_insertion_force_n": optional,
                "inserted_length_mm": optional,
            },
        });
        s["required"] = json!(["t_s", "rendered_insertion_force_n", "rendered_state"]);
        s
    }

    pub fn devices() -> Value {
        json!({
            "title": "cathsense.Devices",
            "description": "The devices beside a frame: robot encoders, target and interlock; wrist rotation",
            "type": "object",
        })
    }

    pub fn event() -> Value {
        json!({
            "title": "cathsense.Event",
            "description": "An annotation of the session",
            "type": "object",
            "properties": {"t_s": number(), "label": {"type": "string"}},
            "required": ["t_s", "label"],
        })
    }
}

/// The channels' topics, in the order their ids are given (from 1), the
/// same in the MCAP export and the Foxglove stream.
pub const TOPICS: [&str; 5] = [
    CATHETER_TOPIC,
    TRANSFORMS_TOPIC,
    FORCES_TOPIC,
    DEVICES_TOPIC,
    EVENTS_TOPIC,
];

/// Every channel: its topic ([`TOPICS`]' order) and JSON Schema.
pub fn channels() -> [(&'static str, Value); 5] {
    [
        (TOPICS[0], schema::scene_update()),
        (TOPICS[1], schema::frame_transforms()),
        (TOPICS[2], schema::forces()),
        (TOPICS[3], schema::devices()),
        (TOPICS[4], schema::event()),
    ]
}

/// A time as Foxglove's {sec, nsec}, from seconds since the Unix epoch.
pub fn stamp(unix_s: f64) -> Value {
    time(unix_s)
}

/// The catheter of one frame: its points as a line strip, the estimate's
/// contact forces as arrows from their loci.
pub fn scene_update(
    stamp: &Value,
    points_mm: &[[f64; 3]],
    contacts: &[(Vector3<f64>, Vector3<f64>)],
    diameter_m: f64,
) -> Value {
    let points: Vec<Value> = points_mm
        .iter()
        .map(|p| json!({"x": p[0] * MM, "y": p[1] * MM, "z": p[2] * MM}))
        .collect();
    let identity = json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let arrows: Vec<Value> = contacts
        .iter()
        .filter(|(_, f)| f.norm() > 0.0)
        .map(|(at_mm, force_n)| {
            let length = ARROW_M_PER_N * force_n.norm();
            json!({
                "pose": {"position": xyz(&(at_mm * MM)), "orientation": quaternion(&x_to(force_n))},
                "shaft_length": 0.7 * length,
                "shaft_diameter": 0.5 * diameter_m,
                "head_length": 0.3 * length,
                "head_diameter": 1.5 * diameter_m,
                "color": {"r": 0.97, "g": 0.32, "b": 0.29, "a": 1.0},
            })
        })
        .collect();
    json!({
        "deletions": [],
        "entities": [{
            "timestamp": stamp,
            "frame_id": "world",
            "id": "catheter",
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": false,
            "metadata": [],
            "arrows": arrows,
            "cubes": [], "spheres": [], "cylinders": [], "triangles": [], "texts": [], "models": [],
            "lines": [{
                "type": 0,
                "pose": identity,
                "thickness": diameter_m,
                "scale_invariant": false,
                "points": points,
                "color": {"r": 1.0, "g": 0.66, "b": 0.2, "a": 1.0},
                "colors": [],
                "indices": [],
            }],
        }],
    })
}

/// World to the port frame: at the first point, x along the catheter.
pub fn port_transform(stamp: &Value, points_mm: &[[f64; 3]]) -> Option<Value> {
    let p = |k: usize| Vector3::new(points_mm[k][0], points_mm[k][1], points_mm[k][2]);
    let first = p(0);
    let ahead = (1..points_mm.len())
        .map(p)
        .find(|q| (q - first).norm() > 1.0)?;
    Some(json!({"transforms": [{
        "timestamp": stamp,
        "parent_frame_id": "world",
        "child_frame_id": "port",
        "translation": xyz(&(first * MM)),
        "rotation": quaternion(&x_to(&(ahead - first))),
    }]}))
}

/// The estimate's contacts: locus (mm) and force (N) of each.
fn contacts_of(estimate: &Value) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let v = |x: &Value| -> Option<Vector3<f64>> {
        let a = x.as_array()?;
        Some(Vector3::new(
            a.first()?.as_f64()?,
            a.get(1)?.as_f64()?,
            a.get(2)?.as_f64()?,
        ))
    };
    estimate["contacts"]
        .as_array()
        .map(|cs| {
            cs.iter()
                .filter_map(|c| Some((v(&c["position"])?, v(&c["force"])?)))
                .collect()
        })
        .unwrap_or_default()
}

/// An annotation as its `/events` message.
fn event_message(event: &protocol::SessionAnnotation) -> Value {
    json!({"t_s": event.t_s, "label": event.label})
}

/// Writes `session` and its `rows` as MCAP into `out`.
pub fn write<W: Write + Seek>(
    out: W,
    session: &SessionDetail,
    rows: &[FrameRow],
) -> Result<W, mcap::McapError> {
    let options = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(format!("cathsense {}", env!("CARGO_PKG_VERSION")));
    let mut writer = mcap::Writer::with_options(out, options)?;
    let mut ids = Vec::new();
    for (topic, schema) in channels() {
        let name = schema["title"].as_str().unwrap_or(topic).to_string();
        let id = writer.add_schema(&name, "jsonschema", schema.to_string().as_bytes())?;
        ids.push(writer.add_channel(id, topic, "json", &BTreeMap::new())?);
    }
    let [catheter, transforms, forces, devices, events] = [ids[0], ids[1], ids[2], ids[3], ids[4]];
    let diameter_m = session.config["catheter"]["outer_diameter_mm"]
        .as_f64()
        .unwrap_or(2.0)
        * MM;
    let start = session.info.started_unix_s;
    let mut sequence = 0u32;
    let mut put = |writer: &mut mcap::Writer<W>, channel_id: u16, t_s: f64, message: &Value| {
        sequence += 1;
        let ns = ((start + t_s).max(0.0) * 1e9).round() as u64;
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: ns,
                publish_time: ns,
            },
            message.to_string().as_bytes(),
        )
    };
    // Messages in log-time order: the annotations among the frames.
    let mut annotations = session.events.iter().peekable();
    for row in rows {
        while let Some(event) = annotations.next_if(|e| e.t_s <= row.t_s) {
            put(&mut writer, events, event.t_s, &event_message(event))?;
        }
        let stamp = time(start + row.t_s);
        let points: Vec<[f64; 3]> = serde_json::from_str(&row.points_mm).unwrap_or_default();
        let estimate: Value = serde_json::from_str(&row.estimate).unwrap_or_default();
        if !points.is_empty() {
            put(
                &mut writer,
                catheter,
                row.t_s,
                &scene_update(&stamp, &points, &contacts_of(&estimate), diameter_m),
            )?;
        }
        if let Some(tf) = port_transform(&stamp, &points) {
            put(&mut writer, transforms, row.t_s, &tf)?;
        }
        put(
            &mut writer,
            forces,
            row.t_s,
            &json!({
                "t_s": row.t_s,
                "frame_insertion_force_n": row.frame_insertion_force_n,
                "rendered_insertion_force_n": row.rendered_insertion_force_n,
                "rendered_axial_force_n": row.rendered_axial_force_n,
                "rendered_uncertainty_n": row.rendered_uncertainty_n,
                "rendered_state": row.rendered_state,
                "reference_insertion_force_n": row.reference_insertion_force_n,
                "inserted_length_mm": row.inserted_length_mm,
            }),
        )?;
        if let Some(d) = row
            .devices
            .as_deref()
            .and_then(|d| serde_json::from_str::<Value>(d).ok())
        {
            put(&mut writer, devices, row.t_s, &d)?;
        }
    }
    for event in annotations {
        put(&mut writer, events, event.t_s, &event_message(event))?;
    }
    writer.finish()?;
    Ok(writer.into_inner())
}

/// [`write`] into memory.
pub fn to_bytes(session: &SessionDetail, rows: &[FrameRow]) -> Result<Vec<u8>, mcap::McapError> {
    write(Cursor::new(Vec::new()), session, rows).map(Cursor::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{SessionAnnotation, SessionInfo};

    fn row(t_s: f64, force: f64) -> FrameRow {
        FrameRow {
            t_s,
            frame_t_s: t_s,
            points_mm: "[[0,0,0],[10,0,0],[20,1,0],[30,3,0]]".into(),
            inserted_length_mm: Some(30.0),
            estimate: json!({"valid": true, "insertion_force": force,
                "contacts": [{"s": 1.0, "position": [30, 3, 0], "force": [0.0, -force, 0.0]}]})
            .to_string(),
            frame_insertion_force_n: Some(force),
            rendered_insertion_force_n: force,
            rendered_axial_force_n: 0.5 * force,
            rendered_uncertainty_n: 0.05,
            rendered_state: "tracking".into(),
            reference_insertion_force_n: Some(force + 0.01),
            reference_axial_force_n: Some(0.5 * force),
            devices: Some(r#"{"robot":{"insertion_mm":30.0}}"#.into()),
        }
    }

    /// Read back with the mcap crate's own reader: every channel has its
    /// schema, the messages are in time order and parse, lengths are in
    /// metres and the arrows point along the contact forces.
    #[test]
    fn a_session_exports_to_mcap_that_reads_back_channel_by_channel() {
        let session = SessionDetail {
            info: SessionInfo {
                id: 1,
                name: "run".into(),
                started_unix_s: 1.8e9,
                duration_s: 1.0,
                frames: 3,
                state: "complete".into(),
            },
            events: vec![SessionAnnotation {
                t_s: 0.04,
                label: "contrast".into(),
            }],
            software_version: "test".into(),
            config: json!({"catheter": {"outer_diameter_mm": 2.0}}),
            analyses: Vec::new(),
        };
        let rows = [row(0.0, 0.1), row(0.033, 0.2), row(0.066, 0.3)];
        let bytes = to_bytes(&session, &rows).unwrap();
        assert!(bytes.starts_with(b"\x89MCAP0\r\n"));
        let mut by_topic: BTreeMap<String, Vec<Value>> = BTreeMap::new();
        let mut last_time = 0;
        for message in mcap::MessageStream::new(&bytes).unwrap() {
            let message = message.unwrap();
            assert!(message.log_time >= last_time, "time order");
            last_time = message.log_time;
            let schema = message.channel.schema.as_ref().expect("a schema");
            assert_eq!(schema.encoding, "jsonschema");
            serde_json::from_slice::<Value>(&schema.data).expect("a JSON Schema");
            assert_eq!(message.channel.message_encoding, "json");
            by_topic
                .entry(message.channel.topic.clone())
                .or_default()
                .push(serde_json::from_slice(&message.data).unwrap());
        }
        assert_eq!(by_topic[CATHETER_TOPIC].len(), 3);
        assert_eq!(by_topic[FORCES_TOPIC].len(), 3);
        assert_eq!(by_topic[TRANSFORMS_TOPIC].len(), 3);
        assert_eq!(by_topic[DEVICES_TOPIC].len(), 3);
        assert_eq!(by_topic[EVENTS_TOPIC][0]["label"], "contrast");
        let forces = &by_topic[FORCES_TOPIC][1];
        assert_eq!(forces["rendered_insertion_force_n"], 0.2);
        let entity = &by_topic[CATHETER_TOPIC][2]["entities"][0];
        let line = &entity["lines"][0];
        assert_eq!(line["points"][3]["x"], 0.03, "metres");
        assert_eq!(line["thickness"], 0.002);
        let arrow = &entity["arrows"][0];
        let q = &arrow["pose"]["orientation"];
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q["w"].as_f64().unwrap(),
            q["x"].as_f64().unwrap(),
            q["y"].as_f64().unwrap(),
            q["z"].as_f64().unwrap(),
        ));
        let along = q * Vector3::x();
        assert!(
            (along - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-9,
            "{along}"
        );
        let length =
            arrow["shaft_length"].as_f64().unwrap() + arrow["head_length"].as_f64().unwrap();
        assert!((length - 0.003).abs() < 1e-12, "10 mm per N: {length}");
        let tf = &by_topic[TRANSFORMS_TOPIC][0]["transforms"][0];
        assert_eq!(tf["child_frame_id"], "port");
    }
}
