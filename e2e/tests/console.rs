//! The console in real headless Chromium against a real server: it goes
//! live, the 3D view and the force plot update with the stream, the view
//! orbits under a mouse drag, and the browser console stays free of errors.

use e2e::cdp::Browser;
use e2e::{artifacts_dir, Server};
use std::time::Duration;

/// How long the console and the server may take to show an action's
/// effect: a wait returns as soon as it shows, and two tests, their servers
/// and browsers share a CI machine's two cores.
const REACTS: Duration = Duration::from_secs(15);

/// The tests on the simulated rig (two 1080p cameras, segmentation and the
/// pipeline in a debug build: the machine's two cores) run alone; the
/// others share the machine among themselves.
static MACHINE: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());

/// A cheap fingerprint of the canvas pixels (FNV-1a over the PNG data URL).
const CANVAS_HASH: &str = "(() => { const s = document.querySelector('#shape-view').toDataURL(); \
    let h = 2166136261; for (let i = 0; i < s.length; i++) { h ^= s.charCodeAt(i); h = Math.imul(h, 16777619) >>> 0; } \
    return h; })()";
const CANVAS_SEQ: &str = "Number(document.querySelector('#shape-view')?.dataset.seq || 0)";
const PLOT_PATH: &str =
    "document.querySelector('#force-plot path.insertion')?.getAttribute('d') || ''";
const PLOT_SAMPLES: &str = "Number(document.querySelector('#force-plot')?.dataset.samples || 0)";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn console_goes_live_and_updates_without_errors() {
    let _shared = MACHINE.read().await;
    let bundle = e2e::workspace_root().join("static/pkg/frontend_bg.wasm");
    assert!(
        bundle.is_file(),
        "{} missing: run scripts/setup to build the console",
        bundle.display()
    );
    let server = Server::start("console", &[]);
    let browser = Browser::launch("console").await;
    let page = browser.new_page().await;
    page.navigate(&server.http_url("/")).await;

    let state = page
        .wait_for(
            "document.querySelector('#conn-state')?.dataset.state === 'live'",
            Duration::from_secs(30),
        )
        .await;
    assert_eq!(state, serde_json::json!(true));
    page.wait_for(
        &format!("{CANVAS_SEQ} > 0 && {PLOT_SAMPLES} > 5"),
        Duration::from_secs(15),
    )
    .await;
    // The frames are a file's, replayed: the header says so.
    page.wait_for(
        "(document.querySelector('#replay-badge')?.textContent || '').startsWith('replay ') && \
         (document.querySelector('#replay-badge')?.title || '').includes('sample-insertion.frames.jsonl')",
        REACTS,
    )
    .await;

    // The 3D view redraws with new snapshots: its sequence number and pixels change.
    let seq_1 = page.eval(CANVAS_SEQ).await.unwrap().as_f64().unwrap();
    let hash_1 = page.eval(CANVAS_HASH).await.unwrap();
    let path_1 = page.eval(PLOT_PATH).await.unwrap();
    tokio::time::sleep(Duration::from_millis(700)).await;
    let seq_2 = page.eval(CANVAS_SEQ).await.unwrap().as_f64().unwrap();
    let hash_2 = page.eval(CANVAS_HASH).await.unwrap();
    let path_2 = page.eval(PLOT_PATH).await.unwrap();
    assert!(
        seq_2 >= seq_1 + 10.0,
        "3D view drew seq {seq_1} then {seq_2} in 0.7 s (expect ~21 at 30 Hz)"
    );
    assert_ne!(hash_1, hash_2, "3D view pixels did not change");
    assert_ne!(path_1, path_2, "force plot did not scroll");
    assert!(
        path_2.as_str().unwrap().starts_with('M'),
        "force path: {path_2}"
    );
    // The rendered estimate's 1-sigma band (closed) and its MA10.
    page.wait_for(
        "(document.querySelector('#force-plot path.band')?.getAttribute('d') || '').endsWith('Z') && \
         (document.querySelector('#force-plot path.ma10')?.getAttribute('d') || '').startsWith('M')",
        REACTS,
    )
    .await;

    // Drag orbits the camera (8 mrad per pixel), the wheel zooms, a
    // double-click resets; the view keeps drawing new frames meanwhile.
    let rect = page
        .eval("(() => { const r = document.querySelector('#shape-view').getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()")
        .await
        .unwrap();
    let r: Vec<f64> = rect
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let centre = (r[0] + r[2] / 2.0, r[1] + r[3] / 2.0);
    let camera_0 = camera(&page).await;
    page.drag(centre, (centre.0 + 100.0, centre.1 + 25.0)).await;
    let camera_1 = camera(&page).await;
    assert!(
        (camera_1[0] - (camera_0[0] - 0.8)).abs() < 1e-3,
        "yaw {camera_0:?} -> {camera_1:?}"
    );
    assert!(
        (camera_1[1] - (camera_0[1] + 0.2)).abs() < 1e-3,
        "pitch {camera_0:?} -> {camera_1:?}"
    );
    page.wheel(centre, -400.0).await;
    let camera_2 = camera(&page).await;
    assert!(
        camera_2[2] > 1.5 * camera_1[2],
        "zoom {camera_1:?} -> {camera_2:?}"
    );
    let seq_3 = page.eval(CANVAS_SEQ).await.unwrap().as_f64().unwrap();
    page.wait_for(&format!("{CANVAS_SEQ} > {seq_3}"), REACTS)
        .await;

    // Units on the numbers; both replayed devices listed as connected.
    let force_text = page
        .eval("document.querySelector('#readout-force').textContent")
        .await
        .unwrap();
    assert!(force_text.as_str().unwrap().ends_with(" N"), "{force_text}");
    let devices = page
        .eval("[...document.querySelectorAll('#devices tbody tr')].map(r => r.dataset.device + ':' + r.querySelector('.badge').textContent)")
        .await
        .unwrap();
    assert_eq!(
        devices,
        serde_json::json!(["replay:connected", "reference-replay:connected"])
    );
    let series = page.eval("[...document.querySelectorAll('#force-plot path.insertion')].map(p => p.dataset.series)").await.unwrap();
    assert_eq!(
        series,
        serde_json::json!(["reference", "balance"]),
        "plotted series"
    );
    let fit_text = page
        .eval("document.querySelector('#readout-fit').textContent")
        .await
        .unwrap();
    // The model the frame was fitted with (a few of the sample's frames
    // need the composite curve).
    assert!(
        fit_text.as_str().unwrap().starts_with("Bezier n=")
            || fit_text.as_str().unwrap().starts_with("composite"),
        "{fit_text}"
    );
    assert!(fit_text.as_str().unwrap().ends_with(" ms"), "{fit_text}");
    let curvature = page
        .eval("document.querySelector('#readout-curvature').textContent")
        .await
        .unwrap();
    assert!(curvature.as_str().unwrap().contains("1/mm"), "{curvature}");
    let stats = page
        .eval("document.querySelector('#link-stats').textContent")
        .await
        .unwrap();
    assert!(stats.as_str().unwrap().contains(" Hz · seq "), "{stats}");
    // Capture to screen, live: the server's capture to publication plus
    // the transit the browser measures, never less than the first.
    page.wait_for(
        "(() => { const m = /capture→screen (\\d+) ms \\(publish (\\d+),/.exec(document.querySelector('#link-stats')?.textContent || ''); \
         return !!m && Number(m[1]) >= Number(m[2]); })()",
        REACTS,
    )
    .await;

    let png = page.screenshot_png().await;
    assert!(png.starts_with(b"\x89PNG"), "screenshot is not a PNG");
    let shot = artifacts_dir().join("console.png");
    std::fs::write(&shot, &png).unwrap();
    eprintln!("screenshot: {}", shot.display());

    let problems = page.console_problems();
    assert!(
        problems.is_empty(),
        "browser console reported problems: {problems:#?}"
    );
}

/// The drawn camera: [yaw rad, pitch rad, zoom].
async fn camera(page: &e2e::cdp::Page) -> Vec<f64> {
    let text = page
        .eval("document.querySelector('#shape-view').dataset.camera")
        .await
        .unwrap();
    text.as_str()
        .unwrap()
        .split(' ')
        .map(|x| x.parse().unwrap())
        .collect()
}

/// In interactive mode the console's robot buttons drive the rig through
/// the REST API: a click moves the robot's target and then its encoder.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn console_buttons_drive_the_rig_in_interactive_mode() {
    let _alone = MACHINE.write().await;
    // The buttons are under test, not the interlock (its own tests hold and
    // resume it): a limit above the rig's estimates.
    let server = Server::start(
        "console_interactive",
        &["--rig", "interactive", "--force-limit", "20"],
    );
    let browser = Browser::launch("console_interactive").await;
    let page = browser.new_page().await;
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "document.querySelector('#robot-insert') !== null",
        Duration::from_secs(30),
    )
    .await;
    let insertion = "(document.querySelector('#robot-insertion')?.textContent || '')";
    page.wait_for(
        &format!("{insertion}.startsWith('40.')"),
        Duration::from_secs(10),
    )
    .await;
    // Insertion starts held by the interlock: resume, then insert.
    page.wait_for(
        "(document.querySelector('#robot-held')?.textContent || '').startsWith('held')",
        REACTS,
    )
    .await;
    page.eval("document.querySelector('#robot-resume').click()")
        .await
        .unwrap();
    page.wait_for(
        "document.querySelector('#robot-held')?.textContent === 'free'",
        REACTS,
    )
    .await;
    page.eval("document.querySelector('#robot-insert').click()")
        .await
        .unwrap();
    // The target goes to 45 mm and the encoder follows (5 mm at 20 mm/s).
    page.wait_for(&format!("{insertion}.includes('→ 45.0 mm')"), REACTS)
        .await;
    page.wait_for(&format!("{insertion}.startsWith('45.0')"), REACTS)
        .await;
    // A finer step, jogged from the keyboard: up inserts 1 mm, down
    // retracts 1 mm, right turns 30 degrees.
    set_value(&page, "#robot-step-mm", "1").await;
    page.wait_for(
        "document.querySelector('#robot-insert')?.textContent === 'insert 1 mm ▶'",
        REACTS,
    )
    .await;
    let press = |key: &str| {
        format!("document.body.dispatchEvent(new KeyboardEvent('keydown', {{ key: '{key}', bubbles: true }}))")
    };
    page.eval(&press("ArrowUp")).await.unwrap();
    page.wait_for(&format!("{insertion}.includes('→ 46.0 mm')"), REACTS)
        .await;
    let robot = || async {
        let r = e2e::http::get(server.addr, protocol::ROBOT_PATH)
            .await
            .unwrap();
        serde_json::from_slice::<serde_json::Value>(&r.body).unwrap()["state"].clone()
    };
    let before = robot().await;
    assert!(
        (before["target_insertion_mm"].as_f64().unwrap() - 46.0).abs() < 1e-9,
        "{before}"
    );
    page.eval(&press("ArrowRight")).await.unwrap();
    let turned = before["target_rotation_deg"].as_f64().unwrap() + 30.0;
    let deadline = std::time::Instant::now() + REACTS;
    while (robot().await["target_rotation_deg"].as_f64().unwrap() - turned).abs() > 1e-9 {
        assert!(
            std::time::Instant::now() < deadline,
            "no turn to {turned} deg"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    page.eval(&press("ArrowDown")).await.unwrap();
    page.wait_for(&format!("{insertion}.includes('→ 45.0 mm')"), REACTS)
        .await;
    let problems = page.console_problems();
    assert!(problems.is_empty(), "browser console: {problems:?}");
}

/// On a server with tokens the console sends the browser to its login page;
/// a wrong token is refused there with the server's reason, an observer's
/// token logs in (an HttpOnly cookie) and the console goes live on it,
/// while the observer's cookie still may not move the robot.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_with_tokens_is_entered_through_the_login_page() {
    let _shared = MACHINE.read().await;
    let store = artifacts_dir().join("console_login.store.sqlite");
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", store.display()));
    }
    let store = store.display().to_string();
    let added = e2e::run_cathsense(&[
        "token", "add", "--role", "observer", "--name", "viewer", "--store", &store,
    ]);
    e2e::assert_success(&added);
    let token = String::from_utf8_lossy(&added.stdout).trim().to_string();
    let server = Server::start("console_login", &["--store", &store]);
    let browser = Browser::launch("console_login").await;
    let page = browser.new_page().await;
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        // Loaded whole: the form's handler is attached (a click before
        // would submit the form natively and reload the page).
        "location.pathname === '/login.html' && !!document.querySelector('#login-form') && document.readyState === 'complete'",
        Duration::from_secs(15),
    )
    .await;
    let submit = |value: &str| {
        format!(
            "document.querySelector('#token').value = {}; document.querySelector('#login-submit').click()",
            serde_json::json!(value)
        )
    };
    page.eval(&submit("cst_not-a-token")).await.unwrap();
    page.wait_for(
        "(document.querySelector('#login-message')?.textContent || '').includes('unknown or revoked token')",
        Duration::from_secs(15),
    )
    .await;
    page.eval(&submit(&token)).await.unwrap();
    page.wait_for(
        "location.pathname === '/' && document.querySelector('#conn-state')?.dataset.state === 'live'",
        Duration::from_secs(30),
    )
    .await;
    page.wait_for(&format!("{PLOT_SAMPLES} > 5"), Duration::from_secs(15))
        .await;
    // The cookie is the observer's: reading works, changing does not.
    let status = page
        .eval("fetch('/api/v1/robot/resume', {method: 'POST'}).then(r => r.status)")
        .await
        .unwrap();
    assert_eq!(status, serde_json::json!(403));
    let cookie_visible = page
        .eval("document.cookie.includes('cathsense_token')")
        .await
        .unwrap();
    assert_eq!(
        cookie_visible,
        serde_json::json!(false),
        "the cookie is HttpOnly"
    );
    let png = page.screenshot_png().await;
    std::fs::write(artifacts_dir().join("console_login.png"), &png).unwrap();
}

/// `cathsense report` on a recorded session: the page opens in Chromium
/// with its metrics table and both plots drawn (screenshot as artifact).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_session_reports_to_a_page_whose_plots_render() {
    let _shared = MACHINE.read().await;
    let store = artifacts_dir().join("report.store.sqlite");
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", store.display()));
    }
    let store = store.display().to_string();
    let server = Server::start("report", &["--store", &store]);
    let started =
        e2e::http::post_json(server.addr, "/api/v1/sessions", r#"{"name": "report run"}"#)
            .await
            .unwrap();
    let id: serde_json::Value = serde_json::from_slice(&started.body).unwrap();
    let id = id["id"].as_i64().unwrap().to_string();
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let stop = e2e::http::post_json(server.addr, &format!("/api/v1/sessions/{id}/stop"), "")
        .await
        .unwrap();
    assert_eq!(stop.status, 200);
    let out = artifacts_dir().join("report");
    let out_text = out.display().to_string();
    let written = e2e::run_cathsense(&[
        "report",
        "--session",
        &id,
        "--store",
        &store,
        "--out",
        &out_text,
    ]);
    e2e::assert_success(&written);
    let browser = Browser::launch("report").await;
    let page = browser.new_page().await;
    page.navigate(&format!("file://{}", out.join("index.html").display()))
        .await;
    page.wait_for(
        "document.readyState === 'complete' && document.querySelectorAll('figure svg').length === 2 && document.querySelectorAll('#phase-plot circle').length > 10",
        Duration::from_secs(10),
    )
    .await;
    let drawn = page
        .eval(
            "[...document.querySelectorAll('figure svg')].map(s => { const r = s.getBoundingClientRect(); \
             return [r.width, r.height, s.querySelectorAll('polyline, path, circle, rect').length]; })",
        )
        .await
        .unwrap();
    for plot in drawn.as_array().unwrap() {
        let [w, h, marks] = [0, 1, 2].map(|k| plot[k].as_f64().unwrap());
        assert!(
            w > 300.0 && h > 200.0 && marks > 10.0,
            "a plot drawn: {plot}"
        );
    }
    let table = page
        .eval("document.querySelector('#metrics').innerText")
        .await
        .unwrap();
    let table = table.as_str().unwrap();
    assert!(
        table.contains("Mean absolute error MAE") && table.contains("N*s"),
        "{table}"
    );
    std::fs::write(
        artifacts_dir().join("report.png"),
        page.screenshot_png().await,
    )
    .unwrap();
}

/// The default console (the rig's aortic-arch run) in Chromium for 20 s:
/// the force rendered in the hand follows the rig's reference sensor, with
/// no spike (when this was filed the stream showed a comb of 4-6 N spikes
/// over a reference below 2 N; `cathsense bench live` measures a minute).
/// The screenshot is an artifact.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_the_default_rig_the_rendered_force_follows_the_reference_without_spikes() {
    let _alone = MACHINE.write().await;
    use futures_util::StreamExt;
    let server = Server::start("console_rig", &["--rig", "aa"]);
    let browser = Browser::launch("console_rig").await;
    let page = browser.new_page().await;
    page.set_size(1920, 1080).await;
    page.navigate(&server.http_url("/")).await;
    let (mut socket, _) = tokio_tungstenite::connect_async(server.ws_url(protocol::STREAM_PATH))
        .await
        .unwrap();
    let settle = std::time::Instant::now() + Duration::from_secs(3);
    let deadline = settle + Duration::from_secs(20);
    let (mut pairs, mut last_frame) = (Vec::new(), 0);
    while let Ok(Some(Ok(message))) = tokio::time::timeout_at(deadline.into(), socket.next()).await
    {
        let tokio_tungstenite::tungstenite::Message::Text(text) = message else {
            continue;
        };
        let snapshot: protocol::Snapshot = serde_json::from_str(&text).unwrap();
        if std::time::Instant::now() < settle {
            continue;
        }
        if let Some((frame, rendered, reference)) =
            server::load::rendered_against_reference(&snapshot)
        {
            if frame != last_frame {
                last_frame = frame;
                pairs.push((rendered, reference));
            }
        }
    }
    // Enough frames for the error's statistics (the debug build estimates
    // the rig's long catheter at 10-15 frames/s; speed is `bench live`'s).
    assert!(pairs.len() > 150, "{} frames in 20 s", pairs.len());
    let mae = pairs.iter().map(|(r, f)| (r - f).abs()).sum::<f64>() / pairs.len() as f64;
    let worst = pairs
        .iter()
        .map(|(r, f)| r - f)
        .fold(f64::NEG_INFINITY, f64::max);
    eprintln!(
        "default rig, 20 s: {} frames, MAE {mae:.3} N, largest excess {worst:.3} N",
        pairs.len()
    );
    assert!(mae < 0.3, "MAE {mae} N against the reference");
    assert!(worst < 1.5, "the hand felt {worst} N above the reference");
    page.wait_for(&format!("{PLOT_SAMPLES} > 100"), REACTS)
        .await;
    // The interlock's limit is drawn, and the legend stays inside the plot.
    page.wait_for("!!document.querySelector('#force-limit')", REACTS)
        .await;
    let overflow = page.eval(LEGEND_OVERFLOW).await.unwrap();
    assert_eq!(
        overflow,
        serde_json::json!([]),
        "legend entries outside the plot"
    );
    // The 3D view draws the rig's registered phantom around the catheter
    // and the estimated contact forces on it.
    page.wait_for(
        "(() => { const v = document.querySelector('#shape-view')?.dataset; \
         return Number(v?.vessels || 0) >= 5 && Number(v?.contacts || 0) >= 1; })()",
        Duration::from_secs(10),
    )
    .await;
    // The cameras' previews, decoded by the browser, with the segmentation.
    page.wait_for(
        "(() => { const l = document.querySelector('#camera-left'), r = document.querySelector('#camera-right'); \
         return l?.complete && l.naturalWidth === 320 && r?.complete && r.naturalWidth === 320 \
         && / [1-9][0-9]* px segmented/.test(document.querySelector('#cameras')?.textContent || ''); })()",
        Duration::from_secs(10),
    )
    .await;
    std::fs::write(
        artifacts_dir().join("console_rig.png"),
        page.screenshot_png().await,
    )
    .unwrap();
    // On a 1366x768 screen the shape, the force plot and the alarms are
    // above the fold.
    page.set_size(1366, 768).await;
    let below = page.eval(BELOW_THE_FOLD).await.unwrap();
    std::fs::write(
        artifacts_dir().join("console_rig_1366x768.png"),
        page.screenshot_png().await,
    )
    .unwrap();
    assert_eq!(below, serde_json::json!([]), "below the fold at 1366x768");
    let overflow = page.eval(LEGEND_OVERFLOW).await.unwrap();
    assert_eq!(
        overflow,
        serde_json::json!([]),
        "legend outside the plot at 1366x768"
    );
}

/// The force plot's legend entries whose box leaves the plot's.
const LEGEND_OVERFLOW: &str = "(() => { const plot = document.querySelector('#force-plot').getBoundingClientRect(); \
    return [...document.querySelectorAll('#force-plot text.legend')].filter(t => { const b = t.getBoundingClientRect(); \
    return b.left < plot.left - 0.5 || b.right > plot.right + 0.5 || b.top < plot.top - 0.5 || b.bottom > plot.bottom + 0.5; }).map(t => t.textContent); })()";

/// The panels an operator watches whose bottom is below the window's.
const BELOW_THE_FOLD: &str = "['#shape-view', '#force-plot', '#alarms'].filter(id => { const e = document.querySelector(id); \
    return !e || e.getBoundingClientRect().bottom > window.innerHeight; })";

/// The console's session panel: record a named session, annotate it, stop
/// it; the store has it, complete, with its annotation.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_is_recorded_annotated_and_stopped_from_the_console() {
    let _shared = MACHINE.read().await;
    let server = Server::start("console_session", &[]);
    let browser = Browser::launch("console_session").await;
    let page = browser.new_page().await;
    page.set_size(1920, 1080).await;
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "document.querySelector('#conn-state')?.dataset.state === 'live' && !!document.querySelector('#session-start')",
        Duration::from_secs(30),
    )
    .await;
    page.eval("document.querySelector('#session-name').value = 'from the console'; document.querySelector('#session-start').click()")
        .await
        .unwrap();
    page.wait_for(
        "(document.querySelector('#session-state')?.textContent || '').startsWith('recording session')",
        REACTS,
    )
    .await;
    // The running session's metrics, from the sessions API.
    page.wait_for(
        "/^\\d+\\.\\d{3} N$/.test(document.querySelector('#metrics-mae')?.textContent || '')",
        Duration::from_secs(8),
    )
    .await;
    page.eval("document.querySelector('#session-label').value = 'tip at the arch'; document.querySelector('#session-annotate').click()")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    std::fs::write(
        artifacts_dir().join("console_session.png"),
        page.screenshot_png().await,
    )
    .unwrap();
    page.eval("document.querySelector('#session-stop').click()")
        .await
        .unwrap();
    page.wait_for(
        "document.querySelector('#session-state')?.textContent === 'not recording'",
        REACTS,
    )
    .await;
    let list = e2e::http::get(server.addr, "/api/v1/sessions")
        .await
        .unwrap();
    let list: serde_json::Value = serde_json::from_slice(&list.body).unwrap();
    let session = &list[0];
    assert_eq!(session["name"], "from the console", "{list}");
    assert_eq!(session["state"], "complete", "{list}");
    assert!(session["frames"].as_u64().unwrap() > 20, "{list}");
    let id = session["id"].as_i64().unwrap();
    let detail = e2e::http::get(server.addr, &format!("/api/v1/sessions/{id}"))
        .await
        .unwrap();
    let detail: serde_json::Value = serde_json::from_slice(&detail.body).unwrap();
    assert_eq!(detail["events"][0]["label"], "tip at the arch", "{detail}");
    let problems = page.console_problems();
    assert!(problems.is_empty(), "browser console: {problems:?}");
    // Off the page before its server goes (its reconnects are not the
    // replay's problems).
    page.navigate("about:blank").await;
    drop(server);

    // The session replayed (`serve --replay`), scrubbed on the console's
    // timeline, on a 1366x768 screen.
    let store = artifacts_dir().join("console_session.store.sqlite");
    let (store, id) = (store.display().to_string(), id.to_string());
    let replay = Server::start(
        "console_session_replay",
        &["--store", &store, "--replay", &id],
    );
    let page = browser.new_page().await;
    page.set_size(1366, 768).await;
    page.navigate(&replay.http_url("/")).await;
    page.wait_for(
        "!!document.querySelector('#replay-timeline') && \
         (document.querySelector('#replay-position')?.textContent || '').includes('/')",
        Duration::from_secs(30),
    )
    .await;
    set_value(&page, "#replay-timeline", "1").await;
    page.wait_for(
        "/^1\\.\\d \\//.test(document.querySelector('#replay-position')?.textContent || '')",
        REACTS,
    )
    .await;
    let state = e2e::http::get(replay.addr, protocol::REPLAY_PATH)
        .await
        .unwrap();
    let state: serde_json::Value = serde_json::from_slice(&state.body).unwrap();
    assert_eq!(state["session_id"].as_i64(), id.parse().ok(), "{state}");
    assert!(
        state["source"]
            .as_str()
            .unwrap()
            .contains("from the console"),
        "{state}"
    );
    let below = page.eval(BELOW_THE_FOLD).await.unwrap();
    std::fs::write(
        artifacts_dir().join("console_session_replay_1366x768.png"),
        page.screenshot_png().await,
    )
    .unwrap();
    assert_eq!(below, serde_json::json!([]), "below the fold at 1366x768");
    let problems = page.console_problems();
    assert!(problems.is_empty(), "browser console: {problems:?}");
}

/// The replay's timeline in the console: pause, scrub to 1 s, double the
/// speed; the server's replay follows (`GET /api/v1/replay`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_replay_timeline_pauses_seeks_and_changes_speed() {
    let _shared = MACHINE.read().await;
    let server = Server::start("console_replay", &[]);
    let browser = Browser::launch("console_replay").await;
    let page = browser.new_page().await;
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "!!document.querySelector('#replay-timeline')",
        Duration::from_secs(30),
    )
    .await;
    let replay = || async {
        let r = e2e::http::get(server.addr, protocol::REPLAY_PATH)
            .await
            .unwrap();
        serde_json::from_slice::<serde_json::Value>(&r.body).unwrap()
    };
    page.eval("document.querySelector('#replay-play').click()")
        .await
        .unwrap();
    page.wait_for(
        "(document.querySelector('#replay-play')?.textContent || '').includes('play')",
        REACTS,
    )
    .await;
    assert_eq!(replay().await["playing"], false);
    set_value(&page, "#replay-timeline", "1").await;
    set_value(&page, "#replay-speed", "2").await;
    tokio::time::sleep(Duration::from_millis(400)).await;
    let state = replay().await;
    assert!(
        (state["position_s"].as_f64().unwrap() - 1.0).abs() < 0.05,
        "{state}"
    );
    assert_eq!(state["speed"], 2.0, "{state}");
    page.wait_for(
        "(document.querySelector('#replay-position')?.textContent || '').startsWith('1.0 /')",
        REACTS,
    )
    .await;
    // Paused on purpose is not a fault: the replay device stays connected.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let health = e2e::http::get(server.addr, protocol::HEALTH_PATH)
        .await
        .unwrap();
    let health: serde_json::Value = serde_json::from_slice(&health.body).unwrap();
    let device = health["devices"]
        .as_array()
        .unwrap()
        .iter()
        .find(|d| d["id"] == "replay")
        .unwrap()
        .clone();
    assert_eq!(
        (device["status"].as_str(), device["detail"].as_str()),
        (Some("connected"), Some("paused")),
        "{device}"
    );
    std::fs::write(
        artifacts_dir().join("console_replay.png"),
        page.screenshot_png().await,
    )
    .unwrap();
    let problems = page.console_problems();
    assert!(problems.is_empty(), "browser console: {problems:?}");
}

/// Sets the control `selector` to `value` as a pick or an edit would: the
/// value, then its change event.
async fn set_value(page: &e2e::cdp::Page, selector: &str, value: &str) {
    page.eval(&format!(
        "(() => {{ const c = document.querySelector('{selector}'); c.value = '{value}'; \
         c.dispatchEvent(new Event('change', {{ bubbles: true }})); }})()"
    ))
    .await
    .unwrap();
}

/// Acknowledges the alarm the expression `alarm` finds in `#alarms`, again
/// if it cleared and came back before the click, until it reads
/// acknowledged.
async fn acknowledge(page: &e2e::cdp::Page, alarm: &str, within: Duration) {
    page.wait_for(
        &format!(
            "(() => {{ const alarm = {alarm}; const ack = document.querySelector('#alarms-ack'); \
             if (alarm?.className === 'alarm' && ack) ack.click(); return alarm?.className === 'acknowledged'; }})()"
        ),
        within,
    )
    .await;
}

/// The rig's force crossing the interlock's limit raises an alarm in
/// `#alarms`; the operator acknowledges it and it stays listed,
/// acknowledged, while the force stays above the limit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_alarm_is_raised_when_the_force_crosses_the_limit_and_acknowledged() {
    let _alone = MACHINE.write().await;
    let server = Server::start("console_alarm", &["--rig", "aa", "--force-limit", "0.3"]);
    let browser = Browser::launch("console_alarm").await;
    let page = browser.new_page().await;
    page.set_size(1920, 1080).await;
    page.navigate(&server.http_url("/")).await;
    let interlock = "[...document.querySelectorAll('#alarms li')].find(li => li.textContent.startsWith('insertion held'))";
    page.wait_for(
        &format!("({interlock})?.className === 'alarm'"),
        Duration::from_secs(30),
    )
    .await;
    // The force hovers about the limit while the scripted operator resumes.
    acknowledge(&page, interlock, Duration::from_secs(30)).await;
    std::fs::write(
        artifacts_dir().join("console_alarm.png"),
        page.screenshot_png().await,
    )
    .unwrap();
}

/// The console's estimator panel: it shows the live method, and choosing
/// icord (at 1920x1080), then ifem (at 1366x768) switches the pipeline
/// (`GET /api/v1/estimator`) and the stream's estimate series, whose legend
/// then names it; choosing a catheter from the library makes it the one
/// the estimators assume; a comparison method is drawn beside the live one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn switching_the_method_from_the_console_changes_the_stream() {
    let _shared = MACHINE.read().await;
    let _ = std::fs::remove_dir_all(artifacts_dir().join("console_method.catheters"));
    let server = Server::start("console_method", &[]);
    let browser = Browser::launch("console_method").await;
    let page = browser.new_page().await;
    page.set_size(1920, 1080).await;
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "document.querySelector('#conn-state')?.dataset.state === 'live' \
         && document.querySelector('#estimator-method')?.value === 'balance' \
         && (document.querySelector('#estimator-state')?.textContent || '').includes('friction')",
        Duration::from_secs(30),
    )
    .await;
    for (method, (width, height)) in [("icord", (1920, 1080)), ("ifem", (1366, 768))] {
        page.set_size(width, height).await;
        switch_method(&server, &page, method).await;
        std::fs::write(
            artifacts_dir().join(format!("console_method_{width}x{height}.png")),
            page.screenshot_png().await,
        )
        .unwrap();
    }
    // The catheter, from the library: one added over REST, chosen in the
    // panel; the header's catheter and the server's settings follow.
    let lab = r#"{"id": "lab-5fr", "length": 1000, "outer_diameter": 1.7, "inner_diameter": 1.2,
                  "youngs_modulus": 1500, "poisson": 0.4, "density": 1.1e-6}"#;
    let added = e2e::http::post_json(server.addr, "/api/v1/catheters", lab)
        .await
        .unwrap();
    assert_eq!(added.status, 201, "{}", added.text());
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "!!document.querySelector('#estimator-catheter option[value=\"lab-5fr\"]')",
        Duration::from_secs(30),
    )
    .await;
    set_value(&page, "#estimator-catheter", "lab-5fr").await;
    page.wait_for(
        "(document.querySelector('#catheter-badge')?.textContent || '').startsWith('catheter lab-5fr')",
        Duration::from_secs(10),
    )
    .await;
    let now = e2e::http::get(server.addr, "/api/v1/estimator")
        .await
        .unwrap();
    let now: serde_json::Value = serde_json::from_slice(&now.body).unwrap();
    assert_eq!(now["catheter"]["id"], "lab-5fr", "{now}");
    // Comparison on: balance's rendered force beside ifem's, in the legend.
    set_value(&page, "#estimator-compare", "balance").await;
    page.wait_for(
        "[...document.querySelectorAll('#force-plot text.legend')].some(t => t.textContent.includes('compare (balance)')) \
         && !!document.querySelector('#force-plot path.comparison')",
        Duration::from_secs(10),
    )
    .await;
    std::fs::write(
        artifacts_dir().join("console_compare.png"),
        page.screenshot_png().await,
    )
    .unwrap();
    let problems = page.console_problems();
    assert!(problems.is_empty(), "browser console: {problems:?}");
}

/// Chooses `method` in the console's estimator panel and waits for the
/// pipeline, the stream's estimate series and the plot's legend to name it.
async fn switch_method(server: &Server, page: &e2e::cdp::Page, method: &str) {
    set_value(page, "#estimator-method", method).await;
    let deadline = std::time::Instant::now() + REACTS;
    loop {
        let now = e2e::http::get(server.addr, "/api/v1/estimator")
            .await
            .unwrap();
        let now: serde_json::Value = serde_json::from_slice(&now.body).unwrap();
        if now["method"] == method {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the pipeline did not switch to {method}: {now}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let series = e2e::newest_in_stream(server, REACTS, |s| {
        s.forces
            .iter()
            .find(|f| f.source == protocol::ForceSource::Estimate && f.id == method)
            .map(|f| f.id.clone())
    })
    .await;
    assert_eq!(series.as_deref(), Some(method));
    page.wait_for(
        &format!(
            "document.querySelector('#estimator-method')?.value === '{method}' \
             && (document.querySelector('#force-plot')?.textContent || '').includes('{method}')"
        ),
        Duration::from_secs(10),
    )
    .await;
}

/// The operator's alarm limit (`#alarm-limit`): set below the rig's
/// force, the rendered force above it raises an alarm that beeps until it
/// is acknowledged, at 1920x1080 and again at 1366x768 (the alarms above
/// the fold); the plot draws the limit, and the browser keeps it across a
/// reload.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_operators_alarm_limit_raises_a_force_alarm_that_beeps() {
    let _alone = MACHINE.write().await;
    // The rig's force (0.4-0.8 N in its first minute) against the limit.
    let server = Server::start("console_alarm_limit", &["--rig", "aa"]);
    let browser = Browser::launch("console_alarm_limit").await;
    let page = browser.new_page().await;
    page.set_size(1920, 1080).await;
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "document.querySelector('#conn-state')?.dataset.state === 'live' && \
         document.querySelector('#alarm-limit')?.value === '1.50'",
        Duration::from_secs(30),
    )
    .await;
    for (limit, (width, height)) in [("0.05", (1920, 1080)), ("0.04", (1366, 768))] {
        page.set_size(width, height).await;
        // From no force alarm (an acknowledged one stays acknowledged while
        // it lasts; a recurrence alarms again).
        set_value(&page, "#alarm-limit", "1.50").await;
        page.wait_for(
            "![...document.querySelectorAll('#alarms li')].some(li => li.textContent.includes('above the alarm limit'))",
            Duration::from_secs(10),
        )
        .await;
        set_value(&page, "#alarm-limit", limit).await;
        let shown = format!("{:.3} N", limit.parse::<f64>().unwrap());
        let force = format!(
            "[...document.querySelectorAll('#alarms li')].find(li => li.textContent.includes('above the alarm limit {shown}'))"
        );
        page.wait_for(
            &format!("({force})?.className === 'alarm' && (document.querySelector('#alarm-limit-line + text')?.textContent || '') === 'alarm {shown}'"),
            Duration::from_secs(15),
        )
        .await;
        // Heard: the console beeps while an alarm is unacknowledged.
        let beeps = page
            .eval("Number(document.querySelector('#alarms')?.dataset.beeps || 0)")
            .await
            .unwrap()
            .as_f64()
            .unwrap();
        page.wait_for(
            &format!("Number(document.querySelector('#alarms')?.dataset.beeps || 0) > {beeps}"),
            Duration::from_secs(6),
        )
        .await;
        acknowledge(&page, &force, Duration::from_secs(15)).await;
        let below = page.eval(BELOW_THE_FOLD).await.unwrap();
        std::fs::write(
            artifacts_dir().join(format!("console_alarm_limit_{width}x{height}.png")),
            page.screenshot_png().await,
        )
        .unwrap();
        assert_eq!(
            below,
            serde_json::json!([]),
            "below the fold at {width}x{height}"
        );
    }
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "document.querySelector('#conn-state')?.dataset.state === 'live' && \
         document.querySelector('#alarm-limit')?.value === '0.04'",
        Duration::from_secs(30),
    )
    .await;
    let problems = page.console_problems();
    assert!(problems.is_empty(), "browser console: {problems:?}");
}

/// The keyboard shortcuts work the controls they name: `2` switches the
/// estimator to icord, `p` pauses the replay, `m` mutes the alarm sound,
/// `a` acknowledges an alarm; a key typed into a field is the field's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keyboard_shortcuts_work_the_controls_they_name() {
    let _shared = MACHINE.read().await;
    let server = Server::start("console_keys", &[]);
    let browser = Browser::launch("console_keys").await;
    let page = browser.new_page().await;
    page.navigate(&server.http_url("/")).await;
    page.wait_for(
        "document.querySelector('#conn-state')?.dataset.state === 'live' && \
         document.querySelector('#estimator-method')?.value === 'balance' && \
         !!document.querySelector('#replay-play')",
        Duration::from_secs(30),
    )
    .await;
    let press = |key: &str| {
        format!("document.body.dispatchEvent(new KeyboardEvent('keydown', {{ key: '{key}', bubbles: true }}))")
    };
    // Typed into the session's name field, a digit is text, not a method.
    page.eval(
        "(() => { const f = document.querySelector('#session-name'); f.focus(); \
         f.dispatchEvent(new KeyboardEvent('keydown', { key: '2', bubbles: true })); })()",
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let get = |path: &'static str| {
        let addr = server.addr;
        async move {
            let r = e2e::http::get(addr, path).await.unwrap();
            serde_json::from_slice::<serde_json::Value>(&r.body).unwrap()
        }
    };
    assert_eq!(get("/api/v1/estimator").await["method"], "balance");
    page.eval(&press("2")).await.unwrap();
    page.wait_for(
        "document.querySelector('#estimator-method')?.value === 'icord'",
        REACTS,
    )
    .await;
    assert_eq!(get("/api/v1/estimator").await["method"], "icord");
    page.eval(&press("p")).await.unwrap();
    page.wait_for(
        "(document.querySelector('#replay-badge')?.textContent || '').includes('paused')",
        REACTS,
    )
    .await;
    assert_eq!(get("/api/v1/replay").await["playing"], false);
    page.eval(&press("m")).await.unwrap();
    page.wait_for(
        "document.querySelector('#alarm-sound')?.checked === false",
        Duration::from_secs(2),
    )
    .await;
    // An alarm (the limit below the force), acknowledged by `a`.
    page.eval(&press("p")).await.unwrap();
    set_value(&page, "#alarm-limit", "0.05").await;
    let force = "[...document.querySelectorAll('#alarms li')].find(li => li.textContent.includes('above the alarm limit'))";
    page.wait_for(
        &format!(
            "(() => {{ const alarm = {force}; if (alarm?.className === 'alarm') {press_a}; \
             return alarm?.className === 'acknowledged'; }})()",
            press_a = press("a")
        ),
        Duration::from_secs(15),
    )
    .await;
    let problems = page.console_problems();
    assert!(problems.is_empty(), "browser console: {problems:?}");
}
