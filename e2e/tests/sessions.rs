//! Sessions recorded by the real server into a real SQLite file: start,
//! annotate, stop, list, read, metrics, export, delete; and a server killed
//! with SIGKILL mid-session leaves it `incomplete`, readable, with all but
//! its last second.

use e2e::{http, Server};
use std::time::Duration;

fn json(response: &http::Response) -> serde_json::Value {
    serde_json::from_slice(&response.body)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", response.text()))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_is_recorded_annotated_measured_exported_and_deleted() {
    let server = Server::start("sessions", &[]);
    let addr = server.addr;
    let started = http::post_json(addr, "/api/v1/sessions", r#"{"name": "bench run 1"}"#)
        .await
        .unwrap();
    assert_eq!(started.status, 201, "{}", started.text());
    let id = json(&started)["id"].as_i64().unwrap();
    let again = http::post_json(addr, "/api/v1/sessions", "{}")
        .await
        .unwrap();
    assert_eq!(again.status, 409, "one session at a time: {}", again.text());
    let unknown = http::post_json(addr, "/api/v1/sessions", r#"{"nmae": "x"}"#)
        .await
        .unwrap();
    assert_eq!(unknown.status, 400);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let event = http::post_json(
        addr,
        &format!("/api/v1/sessions/{id}/events"),
        r#"{"label": "tip at the arch"}"#,
    )
    .await
    .unwrap();
    assert_eq!(event.status, 201, "{}", event.text());
    let empty = http::post_json(
        addr,
        &format!("/api/v1/sessions/{id}/events"),
        r#"{"label": " "}"#,
    )
    .await
    .unwrap();
    assert_eq!(
        (empty.status, json(&empty)["field"].as_str()),
        (422, Some("label"))
    );
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let stopped = http::post_json(addr, &format!("/api/v1/sessions/{id}/stop"), "")
        .await
        .unwrap();
    assert_eq!(stopped.status, 200, "{}", stopped.text());
    let stopped = json(&stopped);
    assert_eq!(stopped["state"], "complete");
    let frames = stopped["frames"].as_u64().unwrap();
    // 3 s of a 30 Hz replay.
    assert!((60..=110).contains(&frames), "{frames} frames in 3 s");
    assert!(
        (stopped["duration_s"].as_f64().unwrap() - 3.0).abs() < 0.5,
        "{stopped}"
    );

    let list = json(&http::get(addr, "/api/v1/sessions").await.unwrap());
    assert_eq!(list[0]["id"], id);
    assert_eq!(list[0]["name"], "bench run 1");
    let detail = json(
        &http::get(addr, &format!("/api/v1/sessions/{id}"))
            .await
            .unwrap(),
    );
    assert_eq!(detail["events"][0]["label"], "tip at the arch");
    assert!(
        detail["events"][0]["t_s"].as_f64().unwrap() > 1.0,
        "{detail}"
    );
    assert_eq!(
        detail["config"]["catheter"]["id"],
        "data/sample-insertion.catheter.json"
    );
    assert_eq!(detail["software_version"], env!("CARGO_PKG_VERSION"));

    let metrics = json(
        &http::get(addr, &format!("/api/v1/sessions/{id}/metrics"))
            .await
            .unwrap(),
    );
    let rendered = &metrics["rendered"];
    assert!(rendered["mae"].as_f64().unwrap() < 0.05, "{metrics}");
    assert!(rendered["fit"].as_f64().unwrap() > 0.0, "{metrics}");
    assert!(rendered["ma10"]["mean"].is_number(), "{metrics}");
    assert!(
        metrics["reference"]["mean"].as_f64().unwrap() > 0.0,
        "{metrics}"
    );
    assert_eq!(metrics["units"]["fit"], "N*s");

    let jsonl = http::get(addr, &format!("/api/v1/sessions/{id}/export?format=jsonl"))
        .await
        .unwrap();
    assert_eq!(jsonl.status, 200);
    let lines: Vec<serde_json::Value> = jsonl
        .text()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, frames);
    assert!(lines[10]["points_mm"].as_array().unwrap().len() > 10);
    assert!(lines[10]["estimate"]["valid"].is_boolean());
    let csv = http::get(addr, &format!("/api/v1/sessions/{id}/export?format=csv"))
        .await
        .unwrap();
    assert!(csv.text().starts_with("t_s,frame_t_s,"), "{}", csv.text());
    assert_eq!(csv.text().lines().count() as u64, frames + 1);
    // MCAP for Foxglove, read back with the mcap crate's reader.
    let mcap = http::get(addr, &format!("/api/v1/sessions/{id}/export?format=mcap"))
        .await
        .unwrap();
    assert_eq!(mcap.status, 200);
    assert_eq!(mcap.header("content-type"), Some("application/x-mcap"));
    let mut per_topic = std::collections::BTreeMap::<String, u64>::new();
    let mut widest_m: f64 = 0.0;
    for message in mcap::MessageStream::new(&mcap.body).expect("an MCAP file") {
        let message = message.expect("a readable message");
        let schema = message
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        *per_topic.entry(message.channel.topic.clone()).or_default() += 1;
        if message.channel.topic == "/catheter" {
            assert_eq!(schema.name, "foxglove.SceneUpdate");
            let update: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
            for p in update["entities"][0]["lines"][0]["points"]
                .as_array()
                .unwrap()
            {
                widest_m = widest_m.max(p["x"].as_f64().unwrap().abs());
            }
        }
    }
    assert_eq!(per_topic["/forces"], frames, "{per_topic:?}");
    assert!(per_topic["/catheter"] >= frames - 2, "{per_topic:?}");
    assert!(per_topic["/tf"] >= frames - 2, "{per_topic:?}");
    assert!(
        widest_m > 0.01 && widest_m < 1.0,
        "positions in metres: {widest_m}"
    );
    let unknown = http::get(addr, &format!("/api/v1/sessions/{id}/export?format=xml"))
        .await
        .unwrap();
    assert_eq!(
        (unknown.status, json(&unknown)["field"].as_str()),
        (422, Some("format"))
    );

    let deleted = http::request(addr, "DELETE", &format!("/api/v1/sessions/{id}"), "")
        .await
        .unwrap();
    assert_eq!(deleted.status, 204);
    let gone = http::get(addr, &format!("/api/v1/sessions/{id}"))
        .await
        .unwrap();
    assert_eq!(gone.status, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_killed_mid_session_leaves_it_incomplete_and_readable() {
    let store = e2e::artifacts_dir().join("sessions-kill.store.sqlite");
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", store.display()));
    }
    let store = store.display().to_string();
    let server = Server::start("sessions-kill", &["--store", &store]);
    let started = http::post_json(server.addr, "/api/v1/sessions", "{}")
        .await
        .unwrap();
    assert_eq!(started.status, 201, "{}", started.text());
    let id = json(&started)["id"].as_i64().unwrap();
    tokio::time::sleep(Duration::from_millis(3000)).await;
    drop(server); // SIGKILL
    let server = Server::start("sessions-kill-after", &["--store", &store]);
    let list = json(&http::get(server.addr, "/api/v1/sessions").await.unwrap());
    let session = &list[0];
    assert_eq!(session["id"], id);
    assert_eq!(session["state"], "incomplete", "{list}");
    let frames = session["frames"].as_u64().unwrap();
    // 3 s at 30 Hz, less at most the last second (and the first frame's wait).
    assert!(frames >= 55, "{frames} frames kept of about 90");
    let export = http::get(server.addr, &format!("/api/v1/sessions/{id}/export"))
        .await
        .unwrap();
    assert_eq!(export.text().lines().count() as u64, frames);
    let next = http::post_json(server.addr, "/api/v1/sessions", "{}")
        .await
        .unwrap();
    assert_eq!(next.status, 201, "a new session starts: {}", next.text());
}

/// `PUT /api/v1/estimator` switches the live method: the stream's estimate
/// series is then icord's; bad values are refused naming the field.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn switching_the_estimator_over_rest_changes_the_stream() {
    let server = Server::start("estimator-switch", &[]);
    let addr = server.addr;
    let current = json(&http::get(addr, "/api/v1/estimator").await.unwrap());
    assert_eq!(current["method"], "balance", "{current}");
    for (body, status, field) in [
        (r#"{"method": "magic"}"#, 422, "method"),
        (r#"{"friction_mu": 7}"#, 422, "friction_mu"),
        (r#"{"vessels": true}"#, 409, "vessels"),
        (r#"{"methd": "icord"}"#, 400, "methd"),
    ] {
        let r = http::request(addr, "PUT", "/api/v1/estimator", body)
            .await
            .unwrap();
        assert_eq!(r.status, status, "{body}: {}", r.text());
        assert_eq!(json(&r)["field"], field, "{body}");
    }
    let switched = http::request(
        addr,
        "PUT",
        "/api/v1/estimator",
        r#"{"method": "icord", "friction_mu": 0.1}"#,
    )
    .await
    .unwrap();
    assert_eq!(switched.status, 200, "{}", switched.text());
    assert_eq!(json(&switched)["method"], "icord");
    let series = e2e::newest_in_stream(&server, Duration::from_secs(3), |s| {
        s.forces
            .iter()
            .find(|f| f.source == protocol::ForceSource::Estimate)
            .map(|f| f.id.clone())
    })
    .await;
    assert_eq!(series.as_deref(), Some("icord"));
    // A second method for comparison: beside the live one, never itself.
    for (body, field) in [
        (r#"{"compare": "magic"}"#, "compare"),
        (r#"{"compare": "icord"}"#, "compare"),
    ] {
        let r = http::request(addr, "PUT", "/api/v1/estimator", body)
            .await
            .unwrap();
        assert_eq!(r.status, 422, "{body}: {}", r.text());
        assert_eq!(json(&r)["field"], field, "{body}");
    }
    let compared = http::request(
        addr,
        "PUT",
        "/api/v1/estimator",
        r#"{"compare": "balance"}"#,
    )
    .await
    .unwrap();
    assert_eq!(compared.status, 200, "{}", compared.text());
    assert_eq!(json(&compared)["compare"], "balance");
    let both = e2e::newest_in_stream(&server, Duration::from_secs(3), |s| {
        let ids: Vec<(protocol::ForceSource, String)> = s
            .forces
            .iter()
            .filter(|f| f.source != protocol::ForceSource::Reference)
            .map(|f| (f.source, f.id.clone()))
            .collect();
        (ids.len() == 2).then_some(ids)
    })
    .await;
    assert_eq!(
        both,
        Some(vec![
            (protocol::ForceSource::Estimate, "icord".to_string()),
            (
                protocol::ForceSource::Comparison,
                "compare:balance".to_string()
            ),
        ])
    );
    // Switching the live method to the compared one ends the comparison.
    let switched = http::request(addr, "PUT", "/api/v1/estimator", r#"{"method": "balance"}"#)
        .await
        .unwrap();
    assert_eq!(
        json(&switched)["compare"],
        serde_json::Value::Null,
        "{}",
        switched.text()
    );
}

/// `POST /api/v1/catheters` adds a checked catheter to the library (then
/// listed and loadable by id); bad values are 422 naming the field, an
/// existing id 409.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_catheter_is_added_over_rest_checked_field_by_field() {
    let _ = std::fs::remove_dir_all(e2e::artifacts_dir().join("catheter-add.catheters"));
    let server = Server::start("catheter-add", &[]);
    let addr = server.addr;
    let good = r#"{"id": "lab-5fr", "length": 1000, "outer_diameter": 1.7, "inner_diameter": 1.2,
                   "youngs_modulus": 1500, "poisson": 0.4, "density": 1.1e-6}"#;
    for (body, status, field) in [
        (
            good.replace("1.7", "-1").as_str().to_owned(),
            422,
            "outer_diameter",
        ),
        (
            good.replace("\"poisson\": 0.4,", "").to_owned(),
            400,
            "poisson",
        ),
        (good.replace("lab-5fr", "../x").to_owned(), 422, "id"),
        (good.replace("density", "densty").to_owned(), 400, "densty"),
    ] {
        let r = http::post_json(addr, "/api/v1/catheters", &body)
            .await
            .unwrap();
        assert_eq!(r.status, status, "{body}: {}", r.text());
        assert_eq!(json(&r)["field"], field, "{body}: {}", r.text());
    }
    let added = http::post_json(addr, "/api/v1/catheters", good)
        .await
        .unwrap();
    assert_eq!(added.status, 201, "{}", added.text());
    assert!(json(&added)["bending_stiffness_nmm2"].as_f64().unwrap() > 0.0);
    let again = http::post_json(addr, "/api/v1/catheters", good)
        .await
        .unwrap();
    assert_eq!(again.status, 409);
    let one = http::get(addr, "/api/v1/catheters/lab-5fr").await.unwrap();
    assert_eq!(one.status, 200, "{}", one.text());
    assert_eq!(json(&one)["length_mm"], 1000.0);

    // The live estimator takes it: the stream's catheter, the library's
    // in-use mark and a session's record follow; an unknown id is 422.
    let unknown = http::request(addr, "PUT", "/api/v1/estimator", r#"{"catheter": "nope"}"#)
        .await
        .unwrap();
    assert_eq!(unknown.status, 422, "{}", unknown.text());
    assert_eq!(json(&unknown)["field"], "catheter");
    let chosen = http::request(
        addr,
        "PUT",
        "/api/v1/estimator",
        r#"{"catheter": "lab-5fr"}"#,
    )
    .await
    .unwrap();
    assert_eq!(chosen.status, 200, "{}", chosen.text());
    let ei = json(&added)["bending_stiffness_nmm2"].as_f64().unwrap();
    assert_eq!(json(&chosen)["catheter"]["bending_stiffness_nmm2"], ei);
    let streamed = e2e::newest_in_stream(&server, Duration::from_secs(3), |s| {
        (s.catheter.id == "lab-5fr").then_some(s.catheter.bending_stiffness_nmm2)
    })
    .await;
    assert_eq!(streamed, Some(ei));
    let listed = json(&http::get(addr, "/api/v1/catheters").await.unwrap());
    let in_use: Vec<&str> = listed
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["in_use"] == true)
        .map(|c| c["id"].as_str().unwrap())
        .collect();
    assert_eq!(in_use, ["lab-5fr"], "{listed}");
}

/// `reanalyze` re-estimates a recorded session with another method from
/// what it recorded (while the server goes on running on the same store),
/// stores the analysis beside the recording (listed in the session's
/// detail), two sessions at once, and a second run skips what is done.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_session_is_reanalysed_with_another_method() {
    let store = e2e::artifacts_dir().join("sessions-reanalyze.store.sqlite");
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", store.display()));
    }
    let store = store.display().to_string();
    let server = Server::start("sessions-reanalyze", &["--store", &store]);
    let started = http::post_json(server.addr, "/api/v1/sessions", "{}")
        .await
        .unwrap();
    let id = json(&started)["id"].as_i64().unwrap();
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let stopped = http::post_json(server.addr, &format!("/api/v1/sessions/{id}/stop"), "")
        .await
        .unwrap();
    let frames = json(&stopped)["frames"].as_u64().unwrap();
    assert!(frames > 40, "{frames} frames recorded");
    // A second session: the two are re-analysed at once (rayon).
    let second_started = http::post_json(server.addr, "/api/v1/sessions", "{}")
        .await
        .unwrap();
    let second_id = json(&second_started)["id"].as_i64().unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    http::post_json(
        server.addr,
        &format!("/api/v1/sessions/{second_id}/stop"),
        "",
    )
    .await
    .unwrap();
    let id_text = id.to_string();
    let args = [
        "reanalyze",
        "--store",
        &store,
        "--all",
        "--method",
        "icord",
        "--json",
    ];
    // The command blocks this test's thread; the server is a process of its own.
    let first = e2e::run_cathsense(&args);
    e2e::assert_success(&first);
    let outcomes = e2e::json_lines(&first.stdout);
    assert_eq!(outcomes.len(), 2, "{outcomes:?}");
    assert!(
        outcomes.iter().all(|o| o["result"] == "analysed"),
        "{outcomes:?}"
    );
    let outcome = outcomes.iter().find(|o| o["session"] == id).unwrap();
    assert_eq!(outcome["result"], "analysed", "{outcome}");
    assert_eq!(
        outcome["analysis"]["frames"].as_u64(),
        Some(frames),
        "{outcome}"
    );
    assert_eq!(outcome["analysis"]["method"], "icord");
    // The sample insertion read again by icord, against the recorded
    // reference: within the clinical requirement, as balance live.
    let mae = outcome["rendered_mae_n"].as_f64().unwrap();
    let recorded = outcome["recorded_mae_n"].as_f64().unwrap();
    assert!(
        mae < 0.1 && recorded < 0.1,
        "icord {mae} N, recorded {recorded} N"
    );
    let detail = json(
        &http::get(server.addr, &format!("/api/v1/sessions/{id}"))
            .await
            .unwrap(),
    );
    assert_eq!(detail["analyses"][0]["method"], "icord", "{detail}");
    let args = [
        "reanalyze",
        "--store",
        &store,
        "--session",
        &id_text,
        "--method",
        "icord",
        "--json",
    ];
    let second = e2e::run_cathsense(&args);
    e2e::assert_success(&second);
    assert_eq!(e2e::json_lines(&second.stdout)[0]["result"], "skipped");
    let args = [
        "reanalyze",
        "--store",
        &store,
        "--session",
        "999",
        "--method",
        "balance",
    ];
    let unknown = e2e::run_cathsense(&args);
    assert_eq!(unknown.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&unknown.stdout).contains("no session 999"));
}

/// `serve --replay SESSION` streams a recorded session as if live: the
/// recorded frames at their recorded times with the recorded reference,
/// `replay` in every snapshot; speed, pause and seek over REST, checked
/// field by field.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_session_replays_as_if_live_with_speed_and_seek() {
    let store = e2e::artifacts_dir().join("sessions-replay.store.sqlite");
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", store.display()));
    }
    let store = store.display().to_string();
    let live = Server::start("sessions-replay-record", &["--store", &store]);
    let started = http::post_json(live.addr, "/api/v1/sessions", r#"{"name": "to replay"}"#)
        .await
        .unwrap();
    let id = json(&started)["id"].as_i64().unwrap();
    tokio::time::sleep(Duration::from_millis(3000)).await;
    http::post_json(live.addr, &format!("/api/v1/sessions/{id}/stop"), "")
        .await
        .unwrap();
    // The harness's server replays the sample frames file: a replay too.
    let file = json(&http::get(live.addr, protocol::REPLAY_PATH).await.unwrap());
    assert_eq!(file["session_id"], serde_json::Value::Null, "{file}");
    assert!(
        file["source"].as_str().unwrap().ends_with(".frames.jsonl"),
        "{file}"
    );
    let recorded = http::get(live.addr, &format!("/api/v1/sessions/{id}/export"))
        .await
        .unwrap();
    let recorded: Vec<serde_json::Value> = recorded
        .text()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    drop(live);

    let id_text = id.to_string();
    let server = Server::start(
        "sessions-replay",
        &["--store", &store, "--replay", &id_text],
    );
    let snapshots = e2e::newest_in_stream(&server, Duration::from_secs(2), |s| Some(vec![s]))
        .await
        .expect("snapshots");
    let snapshot = &snapshots[0];
    let replay = snapshot.replay.as_ref().expect("a replay says so");
    assert_eq!(replay.session_id, Some(id));
    assert!(replay.source.contains("to replay"), "{replay:?}");
    // The frame shown is a recorded one: its time and points as recorded.
    let shape = snapshot.shape.as_ref().expect("a shape");
    let frame = recorded
        .iter()
        .find(|r| (r["t_s"].as_f64().unwrap() - shape.frame_time_s).abs() < 1e-9)
        .unwrap_or_else(|| panic!("frame at {} s is not a recorded one", shape.frame_time_s));
    let first = &frame["points_mm"][0];
    for axis in 0..3 {
        assert!((first[axis].as_f64().unwrap() - shape.centerline_mm[0][axis]).abs() < 1e-9);
    }
    assert!(
        snapshot.forces.iter().any(|s| s.id == "reference"),
        "the recorded reference is the reference"
    );
    // Speed: 2 recorded seconds a second.
    let put = |body: &'static str| http::request(server.addr, "PUT", protocol::REPLAY_PATH, body);
    let before = json(&http::get(server.addr, protocol::REPLAY_PATH).await.unwrap());
    let answer = put(r#"{"speed": 2.0, "position_s": 0.0}"#).await.unwrap();
    assert_eq!(answer.status, 200, "{}", answer.text());
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let after = json(&http::get(server.addr, protocol::REPLAY_PATH).await.unwrap());
    let advanced = after["position_s"].as_f64().unwrap();
    let duration = after["duration_s"].as_f64().unwrap();
    assert!(duration > 2.5, "{after}");
    assert!(
        (1.6..2.4).contains(&advanced),
        "seek to 0 then 1 s at speed 2 reached {advanced} s ({before} -> {after})"
    );
    // Pause holds the playhead.
    put(r#"{"playing": false}"#).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let held =
        json(&http::get(server.addr, protocol::REPLAY_PATH).await.unwrap())["position_s"].as_f64();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let still =
        json(&http::get(server.addr, protocol::REPLAY_PATH).await.unwrap())["position_s"].as_f64();
    assert_eq!(held, still, "paused");
    let fast = put(r#"{"speed": 50}"#).await.unwrap();
    assert_eq!(
        (fast.status, json(&fast)["field"].as_str()),
        (422, Some("speed"))
    );
    let far = put(r#"{"position_s": 1e9}"#).await.unwrap();
    assert_eq!(
        (far.status, json(&far)["field"].as_str()),
        (422, Some("position_s"))
    );
    let unknown = put(r#"{"rate": 2}"#).await.unwrap();
    assert_eq!(unknown.status, 400);
}
