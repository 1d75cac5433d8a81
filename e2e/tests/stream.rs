//! The websocket stream and the health endpoint of a real `cathsense serve`.

use e2e::{http, Server};
use futures_util::StreamExt;
use protocol::{
    DeviceStatus, ForceWindow, Health, Snapshot, Topics, HEALTH_PATH, STREAM_PATH,
    STREAM_SCHEMA_VERSION,
};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// Reads snapshots for `window`, returning each with its arrival time.
async fn read_for<S>(
    socket: &mut S,
    window: Duration,
) -> Vec<(Instant, Snapshot, serde_json::Value)>
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let deadline = Instant::now() + window;
    let mut out = Vec::new();
    while let Ok(Some(message)) = tokio::time::timeout_at(deadline.into(), socket.next()).await {
        let Message::Text(text) = message.expect("websocket read") else {
            continue;
        };
        let raw: serde_json::Value = serde_json::from_str(&text).expect("snapshot is JSON");
        let snapshot: Snapshot = serde_json::from_str(&text)
            .unwrap_or_else(|e| panic!("schema mismatch: {e}: {text:.300}"));
        out.push((Instant::now(), snapshot, raw));
    }
    out
}

/// A stream client with a tiny receive buffer, so that the server's send to
/// it blocks soon after it stops reading.
async fn stalling_client(
    server: &Server,
) -> tokio_tungstenite::WebSocketStream<tokio::net::TcpStream> {
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let tcp = socket.connect(server.addr).await.unwrap();
    tokio_tungstenite::client_async(server.ws_url(STREAM_PATH), tcp)
        .await
        .unwrap()
        .0
}

fn rate_hz(arrivals: &[Instant]) -> f64 {
    let span = arrivals
        .last()
        .unwrap()
        .duration_since(arrivals[0])
        .as_secs_f64();
    (arrivals.len() - 1) as f64 / span
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn snapshots_follow_the_schema_at_25_hz_or_more() {
    let server = Server::start("stream_schema", &[]);
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(STREAM_PATH))
        .await
        .unwrap();
    // Let the replay and the reference series get going, then measure.
    let _warmup = read_for(&mut socket, Duration::from_millis(500)).await;
    let messages = read_for(&mut socket, Duration::from_secs(3)).await;
    assert!(
        messages.len() > 50,
        "only {} snapshots in 3 s",
        messages.len()
    );

    let arrivals: Vec<Instant> = messages.iter().map(|m| m.0).collect();
    let rate = rate_hz(&arrivals);
    assert!(rate >= 25.0, "stream runs at {rate:.1} Hz");

    for pair in messages.windows(2) {
        assert!(
            pair[1].1.seq > pair[0].1.seq,
            "seq must increase: {} then {}",
            pair[0].1.seq,
            pair[1].1.seq
        );
        assert!(
            pair[1].1.server_time_s >= pair[0].1.server_time_s,
            "server time must not go back"
        );
    }
    for (_, snapshot, raw) in &messages {
        assert_eq!(snapshot.schema, STREAM_SCHEMA_VERSION);
        for key in [
            "schema",
            "seq",
            "server_time_s",
            "shape",
            "forces",
            "devices",
            "catheter",
        ] {
            assert!(raw.get(key).is_some(), "snapshot lacks `{key}`");
        }
        let shape = snapshot
            .shape
            .as_ref()
            .expect("the replay delivers a shape");
        // The sample insertion: 200 points, shown as every second and the
        // last (the stream thins to 100), port at the origin, 50-80 mm.
        assert_eq!(shape.centerline_mm.len(), 101);
        assert_eq!(shape.centerline_mm[0], [0.0, 0.0, 0.0]);
        let length = shape.inserted_length_mm.unwrap();
        assert!(
            (49.9..=80.1).contains(&length),
            "inserted length {length} mm"
        );
        assert_eq!(shape.source, "replay");
        let fit = shape
            .fit
            .as_ref()
            .unwrap_or_else(|| panic!("frame not fitted: {:?}", shape.fit_error));
        let length_error = fit.length_error.expect("the sample has inserted lengths");
        assert!(
            length_error.abs() < 0.05,
            "fitted {} mm vs inserted {length} mm",
            fit.length_mm
        );
        assert_eq!(fit.centerline_mm.len(), protocol::FITTED_SAMPLES);
        assert!(fit
            .curvature_per_mm
            .iter()
            .all(|k| k.is_finite() && *k < 0.05));

        let reference = snapshot
            .forces
            .iter()
            .find(|s| s.id == "reference")
            .expect("reference force series");
        assert!(!reference.samples.is_empty());
        for sample in &reference.samples {
            assert!(sample.t_s <= snapshot.server_time_s + 1e-9);
            assert!(
                sample.insertion_force_n >= 0.0 && sample.insertion_force_n < 0.3,
                "{sample:?}"
            );
            assert!(sample.axial_force_n.abs() <= sample.insertion_force_n + 1e-12);
        }
        // The balance estimate runs on every fitted frame, at the same times.
        let estimate = snapshot
            .forces
            .iter()
            .find(|s| s.id == "balance")
            .expect("balance estimate series");
        assert_eq!(estimate.source, protocol::ForceSource::Estimate);
        let matched: Vec<f64> = estimate
            .samples
            .iter()
            .filter_map(|e| {
                reference
                    .samples
                    .iter()
                    .find(|r| r.t_s == e.t_s)
                    .map(|r| (e.insertion_force_n - r.insertion_force_n).abs())
            })
            .collect();
        assert!(
            matched.len() + 2 >= estimate.samples.len(),
            "estimate and reference samples do not pair"
        );
        let mae = matched.iter().sum::<f64>() / matched.len().max(1) as f64;
        assert!(
            mae < 0.04,
            "balance estimate MAE {mae} N against the replayed reference"
        );
        let replay = snapshot
            .devices
            .iter()
            .find(|d| d.id == "replay")
            .expect("replay device");
        assert_eq!(replay.status, DeviceStatus::Connected);
    }
    // The replayed force reaches the sample's documented peak within a pass (3 s).
    let peak = messages
        .iter()
        .flat_map(|m| {
            m.1.forces
                .iter()
                .filter(|s| s.id == "reference")
                .flat_map(|s| s.samples.iter().map(|x| x.insertion_force_n))
        })
        .fold(0.0, f64::max);
    assert!(
        (0.15..0.25).contains(&peak),
        "peak reference force {peak} N"
    );

    let health = http::get(server.addr, HEALTH_PATH).await.unwrap();
    assert_eq!(health.status, 200);
    assert!(health
        .header("content-type")
        .unwrap()
        .starts_with("application/json"));
    let health: Health = serde_json::from_slice(&health.body).unwrap();
    assert_eq!(health.version, env!("CARGO_PKG_VERSION"));
    assert!(health.uptime_s > 3.0, "uptime {} s", health.uptime_s);
    assert_eq!(health.connected_devices, 2, "{:?}", health.devices);
    let replay_rate = health.devices[0].sample_rate_hz.unwrap();
    assert!(
        (replay_rate - 30.0).abs() < 3.0,
        "replay at {replay_rate} Hz, file is 30 Hz"
    );
    assert!((health.catheter.bending_stiffness_nmm2 - 715.7).abs() < 0.5);

    let missing = http::get(server.addr, "/api/v1/nope").await.unwrap();
    assert_eq!(missing.status, 404);
    assert!(
        missing.text().contains("no such endpoint: /api/v1/nope"),
        "{}",
        missing.text()
    );
    let index = http::get(server.addr, "/").await.unwrap();
    assert_eq!(index.status, 200);
    assert!(index.text().contains("/pkg/frontend.js"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_stops_reading_skips_snapshots_and_slows_no_one() {
    let server = Server::start("stream_slow_client", &[]);

    let mut stalled = stalling_client(&server).await;
    let first = read_for(&mut stalled, Duration::from_millis(300)).await;
    let last_seq_before = first
        .last()
        .expect("stalled client got snapshots before stalling")
        .1
        .seq;

    // It now reads nothing for 6 s while a second client measures the stream.
    let (mut healthy, _) = tokio_tungstenite::connect_async(server.ws_url(STREAM_PATH))
        .await
        .unwrap();
    let _ = read_for(&mut healthy, Duration::from_secs(2)).await;
    let measured = read_for(&mut healthy, Duration::from_secs(4)).await;
    let arrivals: Vec<Instant> = measured.iter().map(|m| m.0).collect();
    let rate = rate_hz(&arrivals);
    assert!(
        rate >= 25.0,
        "second client got {rate:.1} Hz while the first one stalled"
    );
    // Latest-only delivery may skip a snapshot under scheduler jitter, but a
    // reading client on loopback gets nearly all of them.
    let newest_seq = measured.last().unwrap().1.seq;
    let published = newest_seq - measured[0].1.seq + 1;
    assert!(
        measured.len() as f64 >= 0.97 * published as f64,
        "reading client got {} of {published} snapshots",
        measured.len()
    );

    // When the stalled client reads again it gets a few buffered snapshots,
    // then the newest: it skipped the ones published while it was stuck, and
    // no backlog of the 6 s is queued for it.
    let resumed = read_for(&mut stalled, Duration::from_millis(1500)).await;
    let seqs: Vec<u64> = resumed.iter().map(|m| m.1.seq).collect();
    assert!(seqs.iter().all(|&s| s > last_seq_before));
    let published_meanwhile = newest_seq - last_seq_before;
    eprintln!("stalled client: {} snapshots after resuming, {published_meanwhile} published while stalled", seqs.len());
    assert!(
        (seqs.len() as u64) < published_meanwhile,
        "stalled client received {} snapshots after resuming, as many as the {published_meanwhile} published: not skipped",
        seqs.len()
    );
    assert!(
        seqs.windows(2).any(|w| w[1] > w[0] + 1),
        "no gap in the resumed client's seqs: {seqs:?}"
    );
    assert!(
        *seqs.last().unwrap() >= newest_seq,
        "resumed client is not at the newest snapshot"
    );
}

/// A client that reads nothing for longer than the server's send timeout
/// (10 s) is dropped: once it reads again it gets what the kernel buffered,
/// then the end of the stream, and the server says why in its log.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_reads_nothing_for_ten_seconds_is_dropped() {
    let server = Server::start("stream_dropped_client", &[]);
    let mut stalled = stalling_client(&server).await;
    assert!(!read_for(&mut stalled, Duration::from_millis(300))
        .await
        .is_empty());
    tokio::time::sleep(Duration::from_secs(13)).await;
    let deadline = Instant::now() + Duration::from_secs(5);
    let ended = loop {
        match tokio::time::timeout_at(deadline.into(), stalled.next()).await {
            Err(_) => break false,
            Ok(None) | Ok(Some(Err(_))) | Ok(Some(Ok(Message::Close(_)))) => break true,
            Ok(Some(Ok(_))) => continue,
        }
    };
    assert!(ended, "the stalled client was not dropped");
    let log =
        std::fs::read_to_string(e2e::artifacts_dir().join("stream_dropped_client.server.log"))
            .unwrap();
    assert!(
        log.contains("dropping a websocket client that read nothing"),
        "{log}"
    );
}

/// `serve --estimator icord`: the live estimate is icord's, named after it,
/// within the clinical requirement against the replayed reference.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_estimator_can_be_icord() {
    let server = e2e::Server::start("stream_icord", &["--estimator", "icord"]);
    let forces = e2e::newest_in_stream(&server, std::time::Duration::from_secs(8), |s| {
        (!s.forces.is_empty()).then_some(s.forces)
    })
    .await
    .expect("force series");
    assert!(forces.iter().all(|s| s.id != "balance"), "{forces:?}");
    let estimate = forces
        .iter()
        .find(|s| s.id == "icord")
        .expect("icord series");
    assert_eq!(estimate.source, protocol::ForceSource::Estimate);
    assert!(estimate.label.contains("icord"));
    let reference = forces
        .iter()
        .find(|s| s.id == "reference")
        .expect("reference");
    let errors: Vec<f64> = estimate
        .samples
        .iter()
        .filter_map(|e| {
            reference
                .samples
                .iter()
                .find(|r| r.t_s == e.t_s)
                .map(|r| (e.insertion_force_n - r.insertion_force_n).abs())
        })
        .collect();
    assert!(errors.len() > 20, "{} paired samples", errors.len());
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!(mae < 0.2, "icord MAE {mae} N live");
}

/// The sample replay with poisoned frames (a coordinate of 1e308, a frame
/// of two points): the stream goes on, the estimates go on after them, the
/// bad frames are reported (held, with the reason) and no rendered force
/// leaves the reference's range; health reports the estimate's state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poisoned_frames_are_held_over_and_the_stream_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let sample =
        std::fs::read_to_string(e2e::workspace_root().join("data/sample-insertion.frames.jsonl"))
            .unwrap();
    let mut lines: Vec<serde_json::Value> = sample
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    lines[30]["points"][5][1] = serde_json::json!(1e308);
    let two: Vec<serde_json::Value> = lines[50]["points"].as_array().unwrap()[..2].to_vec();
    lines[50]["points"] = serde_json::Value::Array(two);
    let frames = dir.path().join("poisoned.frames.jsonl");
    let text: Vec<String> = lines.iter().map(|v| v.to_string()).collect();
    std::fs::write(&frames, text.join("\n")).unwrap();
    let truth = e2e::workspace_root().join("data/sample-insertion.truth.jsonl");
    let server = Server::start(
        "stream_poisoned",
        &[
            "--frames",
            frames.to_str().unwrap(),
            "--truth",
            truth.to_str().unwrap(),
        ],
    );
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(STREAM_PATH))
        .await
        .unwrap();
    // Two passes of the 3 s replay.
    let messages = read_for(&mut socket, Duration::from_secs(7)).await;
    assert!(
        messages.len() > 100,
        "only {} snapshots in 7 s",
        messages.len()
    );
    let reasons: Vec<String> = messages
        .iter()
        .filter_map(|(_, s, _)| s.estimate_status.as_ref()?.reason.clone())
        .collect();
    assert!(
        reasons.iter().any(|r| r.contains("1e308 mm")),
        "{reasons:?}"
    );
    assert!(
        reasons.iter().any(|r| r.contains("2 points: at least 4")),
        "{reasons:?}"
    );
    // Estimates keep coming to the end, tracking.
    let last = &messages.last().unwrap().1;
    let status = last.estimate_status.as_ref().expect("estimate status");
    let estimate = last
        .forces
        .iter()
        .find(|s| s.id == "balance")
        .expect("estimate series");
    let newest = estimate.samples.last().unwrap();
    assert!(
        last.server_time_s - newest.t_s < 0.5,
        "the newest estimate is {} s old",
        last.server_time_s - newest.t_s
    );
    assert!(
        ["tracking", "held"].contains(&status.state.as_str()),
        "{status:?}"
    );
    // The sample's reference stays below 0.25 N: nothing rendered far
    // above it.
    let peak = estimate
        .samples
        .iter()
        .map(|s| s.insertion_force_n)
        .fold(0.0, f64::max);
    assert!(peak < 0.5, "rendered {peak} N");
    let health = http::get(server.addr, HEALTH_PATH).await.unwrap();
    let health: Health = serde_json::from_slice(&health.body).unwrap();
    assert!(health.estimate.is_some(), "{health:?}");
}

/// A Foxglove WebSocket client (`foxglove.websocket.v1`): serverInfo, the
/// advertised channels with their schemas, and once subscribed, binary
/// message data (opcode 1, subscription id, log time) carrying the
/// catheter in metres and the forces.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foxglove_client_subscribes_and_decodes_the_live_channels() {
    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let server = Server::start("stream_foxglove", &[]);
    let mut request = server
        .ws_url("/api/v1/foxglove")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    let (mut socket, response) = tokio_tungstenite::connect_async(request).await.unwrap();
    assert_eq!(
        response
            .headers()
            .get("sec-websocket-protocol")
            .and_then(|v| v.to_str().ok()),
        Some("foxglove.websocket.v1")
    );
    let mut text = Vec::new();
    while text.len() < 2 {
        if let Some(Ok(Message::Text(t))) = socket.next().await {
            text.push(serde_json::from_str::<serde_json::Value>(&t).unwrap());
        }
    }
    assert_eq!(text[0]["op"], "serverInfo");
    assert_eq!(text[1]["op"], "advertise");
    let channels = text[1]["channels"].as_array().unwrap();
    let id_of = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} advertised: {channels:?}"))["id"]
            .as_u64()
            .unwrap()
    };
    let scene = channels.iter().find(|c| c["topic"] == "/catheter").unwrap();
    assert_eq!(scene["schemaName"], "foxglove.SceneUpdate");
    assert_eq!(scene["schemaEncoding"], "jsonschema");
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 10, "channelId": id_of("/catheter")},
        {"id": 11, "channelId": id_of("/forces")},
    ]});
    socket
        .send(Message::Text(subscribe.to_string().into()))
        .await
        .unwrap();
    let (mut scenes, mut forces) = (0, 0);
    let deadline = Instant::now() + Duration::from_secs(3);
    while let Ok(Some(Ok(message))) = tokio::time::timeout_at(deadline.into(), socket.next()).await
    {
        let Message::Binary(frame) = message else {
            continue;
        };
        assert_eq!(frame[0], 1, "message data");
        let subscription = u32::from_le_bytes(frame[1..5].try_into().unwrap());
        let log_time_ns = u64::from_le_bytes(frame[5..13].try_into().unwrap());
        assert!(
            log_time_ns > 1_600_000_000 * 1_000_000_000,
            "Unix time in ns"
        );
        let payload: serde_json::Value = serde_json::from_slice(&frame[13..]).unwrap();
        match subscription {
            10 => {
                scenes += 1;
                let points = payload["entities"][0]["lines"][0]["points"]
                    .as_array()
                    .unwrap();
                let x = points.last().unwrap()["x"].as_f64().unwrap();
                assert!(x.abs() < 1.0 && points.len() > 10, "metres: {x}");
            }
            11 => {
                forces += 1;
                assert!(
                    payload["rendered_insertion_force_n"].is_number(),
                    "{payload}"
                );
            }
            other => panic!("a message for subscription {other}, never made"),
        }
    }
    assert!(
        scenes > 30 && forces > 30,
        "{scenes} scenes, {forces} forces in 3 s"
    );
}

/// The simulated rig's camera rate, frames/s.
const RIG_RATE_HZ: f64 = 30.0;

/// Reads the raw text messages of `socket` for `window`.
async fn texts_for<S>(socket: &mut S, window: Duration) -> Vec<String>
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let deadline = Instant::now() + window;
    let mut out = Vec::new();
    while let Ok(Some(message)) = tokio::time::timeout_at(deadline.into(), socket.next()).await {
        if let Message::Text(text) = message.expect("websocket read") {
            out.push(text.to_string());
        }
    }
    out
}

/// On the longest rig scenario, a console client (every topic, the forces
/// as increments) receives at most 250 kB/s; its force window rebuilt
/// from the increments is the one a client of whole snapshots receives;
/// a client that names no topics gets whole snapshots of the default ones;
/// an unknown topic is refused, named.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_console_client_receives_at_most_250_kb_per_second() {
    let server = Server::start("stream_bytes", &["--rig", "aa"]);
    let console_path = format!("{STREAM_PATH}?topics={}", Topics::all().to_query());
    let (mut console, _) = tokio_tungstenite::connect_async(server.ws_url(&console_path))
        .await
        .unwrap();
    let (mut whole, _) = tokio_tungstenite::connect_async(server.ws_url(STREAM_PATH))
        .await
        .unwrap();
    // The rig's first frames (its stereo pipeline starting), then measure
    // both clients over the same span.
    let (console_warmup, _) = tokio::join!(
        texts_for(&mut console, Duration::from_secs(3)),
        texts_for(&mut whole, Duration::from_secs(3))
    );
    let span = Duration::from_secs(8);
    let (console_texts, whole_texts) =
        tokio::join!(texts_for(&mut console, span), texts_for(&mut whole, span));
    let bytes: usize = console_texts.iter().map(String::len).sum();
    let rate_kb_s = bytes as f64 / span.as_secs_f64() / 1e3;
    let whole_kb_s =
        whole_texts.iter().map(String::len).sum::<usize>() as f64 / span.as_secs_f64() / 1e3;
    println!(
        "console client: {} messages, {rate_kb_s:.0} kB/s; whole snapshots: {} messages, {whole_kb_s:.0} kB/s",
        console_texts.len(),
        whole_texts.len()
    );
    // The parallel tests' servers share the machine's cores, so the rig's
    // pipeline may keep up with fewer than its 30 frames a second: the
    // bytes per snapshot (less the camera previews, which are sent every
    // two seconds whatever the rate) are scaled to the full rate.
    let parse = |t: &String| -> Snapshot { serde_json::from_str(t).expect("schema") };
    let console_snapshots: Vec<Snapshot> = console_texts.iter().map(parse).collect();
    let n = console_texts.len() as f64;
    assert!(
        n >= 15.0 * span.as_secs_f64(),
        "only {n} messages in {span:?}"
    );
    let preview_bytes: usize = console_snapshots
        .iter()
        .map(|snapshot| {
            if snapshot.cameras.is_empty() {
                0
            } else {
                serde_json::to_string(&snapshot.cameras).unwrap().len()
            }
        })
        .sum();
    let full_rate_kb_s = ((bytes - preview_bytes) as f64 / n * RIG_RATE_HZ
        + preview_bytes as f64 / span.as_secs_f64())
        / 1e3;
    println!("at the rig's full rate: {full_rate_kb_s:.0} kB/s");
    assert!(rate_kb_s <= 250.0, "{rate_kb_s:.0} kB/s");
    assert!(
        full_rate_kb_s <= 250.0,
        "{full_rate_kb_s:.0} kB/s at 30 frames/s"
    );

    let mut window = ForceWindow::default();
    let mut rebuilt = std::collections::HashMap::new();
    let mut increments = 0;
    let warmup = console_warmup.iter().map(parse);
    for mut snapshot in warmup.chain(console_snapshots.iter().cloned()) {
        increments += usize::from(snapshot.forces_increment);
        window.complete(&mut snapshot);
        rebuilt.insert(snapshot.seq, snapshot.forces);
    }
    assert!(
        increments > console_texts.len() / 2,
        "{increments} increments"
    );
    assert!(
        console_snapshots.iter().all(|s| s.shape.is_some()),
        "the shape topic"
    );
    // The cameras topic: both cameras' previews every two seconds (the
    // debug build's rig may run slower than real time), in the bytes above.
    let previews: Vec<&protocol::CameraPreview> =
        console_snapshots.iter().flat_map(|s| &s.cameras).collect();
    assert!(
        previews.len() >= 4,
        "{} camera previews in {span:?}",
        previews.len()
    );
    assert!(
        previews
            .iter()
            .all(|p| p.width_px == 320 && p.segmented_px > 0),
        "previews of the segmented images"
    );
    let mut compared = 0;
    for text in &whole_texts {
        let snapshot = parse(text);
        assert!(!snapshot.forces_increment && snapshot.cameras.is_empty());
        assert!(snapshot.recording.is_none() && snapshot.replay.is_none());
        assert!(!snapshot.devices.is_empty() && snapshot.shape.is_some());
        let Some(forces) = rebuilt.get(&snapshot.seq) else {
            continue;
        };
        compared += 1;
        assert_eq!(forces.len(), snapshot.forces.len(), "seq {}", snapshot.seq);
        for (mine, theirs) in forces.iter().zip(&snapshot.forces) {
            assert_eq!(mine.id, theirs.id);
            // The same samples (the window's first may differ by one at
            // the millisecond rounding of its edge).
            let n = mine.samples.len().min(theirs.samples.len());
            assert!(
                mine.samples.len().abs_diff(theirs.samples.len()) <= 1,
                "seq {}, series {}: rebuilt {} samples ({:?} .. {:?}), whole {} ({:?} .. {:?})",
                snapshot.seq,
                mine.id,
                mine.samples.len(),
                mine.samples.first().map(|s| s.t_s),
                mine.samples.last().map(|s| s.t_s),
                theirs.samples.len(),
                theirs.samples.first().map(|s| s.t_s),
                theirs.samples.last().map(|s| s.t_s),
            );
            assert_eq!(
                mine.samples[mine.samples.len() - n..],
                theirs.samples[theirs.samples.len() - n..],
                "seq {}, series {}",
                snapshot.seq,
                mine.id
            );
        }
    }
    assert!(compared > 100, "only {compared} snapshots in common");

    let refused = tokio_tungstenite::connect_async(
        server.ws_url(&format!("{STREAM_PATH}?topics=shape,camera")),
    )
    .await;
    let Err(tokio_tungstenite::tungstenite::Error::Http(response)) = refused else {
        panic!("an unknown topic was not refused");
    };
    assert_eq!(response.status(), 400);
    let body = String::from_utf8_lossy(response.body().as_deref().unwrap_or_default()).to_string();
    let error: protocol::ApiError = serde_json::from_str(&body).expect("a JSON error");
    assert!(error.error.contains("\"camera\""), "{body}");
    assert_eq!(error.field.as_deref(), Some("topics"));
}
