//! Bounded loopback load tests: twenty websocket clients reading at full
//! rate and a REST client at 50 requests a second (`server::load`, the load
//! `bench soak` keeps up for minutes), on the sample replay and on the
//! longest rig scenario (both 30 Hz): the pipeline keeps estimating and
//! publishing at the frame rate, every client gets nearly every snapshot,
//! every request is answered.

use e2e::Server;
use server::load::{under_load, Load};
use std::time::Duration;

/// One load test at a time: each measures what its own server keeps up
/// with, not what two loaded servers sharing the cores do.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const CLIENTS: usize = 20;
const REQUESTS_PER_S: f64 = 50.0;
const WINDOW: Duration = Duration::from_secs(5);

async fn load_on(server: &Server) -> Load {
    let load = under_load(
        &server.ws_url(protocol::STREAM_PATH),
        server.addr,
        protocol::HEALTH_PATH,
        CLIENTS,
        REQUESTS_PER_S,
        WINDOW,
    )
    .await;
    eprintln!(
        "under load: {} snapshots of {} frames published in {WINDOW:?}, clients got {}-{} snapshots of {}-{} frames (longest wait {:.2} s), {} requests answered",
        load.published,
        load.frames,
        load.received.iter().min().unwrap_or(&0),
        load.received.iter().max().unwrap_or(&0),
        load.frames_received.iter().min().unwrap_or(&0),
        load.frames_received.iter().max().unwrap_or(&0),
        load.longest_gap_s,
        load.answered
    );
    load
}

/// The longest a client may wait between two snapshots under load, s: the
/// stream never stalls (a silent sensor still publishes every 0.5 s).
const LONGEST_GAP_S: f64 = 1.0;

/// What a loaded window must keep.
struct Kept {
    /// Frames estimated and published a second.
    hz: f64,
    /// Share of the REST requests the client means to send in the window
    /// that it sent (each waits for the one before).
    answered: f64,
    /// Share of the frames every websocket client is shown (a client
    /// behind skips to the newest snapshot, by design).
    client_frames: f64,
}

/// The frame rate held under load: at least `kept.hz` frames estimated and
/// published a second, every client shown nearly all of them without a
/// stall, every REST request answered.
fn assert_kept(load: &Load, kept: Kept) {
    assert!(load.failed.is_empty(), "REST failures: {:?}", load.failed);
    assert!(load.broken.is_empty(), "{:?}", load.broken);
    assert!(
        load.answered as f64 >= kept.answered * REQUESTS_PER_S * WINDOW.as_secs_f64(),
        "{} health requests answered in 5 s",
        load.answered
    );
    assert!(
        load.longest_gap_s <= LONGEST_GAP_S,
        "a client waited {:.2} s for a snapshot",
        load.longest_gap_s
    );
    let least = kept.hz * WINDOW.as_secs_f64();
    assert!(
        load.frames as f64 >= least,
        "{} frames shown in 5 s",
        load.frames
    );
    assert!(
        load.published as f64 >= least,
        "{} snapshots published in 5 s",
        load.published
    );
    assert_eq!(load.frames_received.len(), CLIENTS);
    for (k, &got) in load.frames_received.iter().enumerate() {
        assert!(
            got as f64 >= kept.client_frames * load.frames as f64,
            "client {k} saw {got} of {} frames",
            load.frames
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_clients_and_fifty_requests_a_second_keep_the_stream_at_the_frame_rate() {
    let _alone = ONE_AT_A_TIME.lock().await;
    let server = Server::start("load", &[]);
    // Let the replay settle (first frames, the estimator's warm start).
    tokio::time::sleep(Duration::from_secs(2)).await;
    // The replay is 30 Hz: at least 24 frames a second under the load.
    assert_kept(
        &load_on(&server).await,
        Kept {
            hz: 24.0,
            answered: 0.8,
            client_frames: 0.9,
        },
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_longest_rig_scenario_keeps_its_rate_under_the_same_load() {
    let _alone = ONE_AT_A_TIME.lock().await;
    // aa (the aortic arch) inserts the most catheter: the longest shapes to
    // fit and estimate, the largest snapshots to send. Its cameras at a
    // quarter of 1080p: in a debug build the simulator's two 1080p cameras
    // (rendering, sensor noise, segmentation) and the pipeline together
    // fill both cores of a CI machine, and the window would measure the
    // simulator's share of them, not the load's.
    let server = Server::start("load_rig", &["--rig", "aa", "--rig-cameras", "960x540"]);
    // Past the approach, into the vessels: the catheter seen at length.
    tokio::time::sleep(Duration::from_secs(6)).await;
    // The rig's own rate falls as the catheter lengthens (and a debug
    // build estimates a long catheter below 30 Hz): the loaded window is
    // held to the rate one quiet reader sees just before and just after
    // it, not to a fixed figure. At 40 % of it: a serving path that
    // blocked the pipeline (a lock held while sending, the pipeline's
    // worker taken by clients' tasks) stops it for seconds (the longest
    // wait) or cuts it to a fraction; the share of the cores the load
    // itself takes from a machine the debug rig already fills (a CI host
    // lending its cores elsewhere) cost it 43 % at worst on this machine,
    // and the REST client's sequential requests and the frames a client
    // behind skips a quarter.
    // What the release build keeps under this load is `bench soak`'s
    // frames-per-second figure.
    let url = server.ws_url(protocol::STREAM_PATH);
    let quiet = |window| under_load(&url, server.addr, protocol::HEALTH_PATH, 1, 1.0, window);
    let before = quiet(WINDOW / 2).await;
    let loaded = load_on(&server).await;
    let after = quiet(WINDOW / 2).await;
    let quiet_hz = (before.frames + after.frames) as f64 / WINDOW.as_secs_f64();
    eprintln!("without the load: {quiet_hz:.1} frames a second");
    assert!(
        quiet_hz >= 10.0,
        "the rig shows {quiet_hz:.1} frames a second alone"
    );
    assert_kept(
        &loaded,
        Kept {
            hz: 0.4 * quiet_hz,
            answered: 0.5,
            client_frames: 0.75,
        },
    );
}
