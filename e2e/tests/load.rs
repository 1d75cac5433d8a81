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
        "under load: {} snapshots of {} frames published in {WINDOW:?}, clients got {}-{}, {} requests answered",
        load.published,
        load.frames,
        load.received.iter().min().unwrap_or(&0),
        load.received.iter().max().unwrap_or(&0),
        load.answered
    );
    load
}

/// The frame rate held under load: at least 95 % of `hz` frames estimated
/// and published a second, every client nearly all of them, every REST request
/// answered.
fn assert_kept(load: &Load, hz: f64) {
    assert!(load.failed.is_empty(), "REST failures: {:?}", load.failed);
    assert!(load.broken.is_empty(), "{:?}", load.broken);
    assert!(
        load.answered as f64 >= 0.8 * REQUESTS_PER_S * WINDOW.as_secs_f64(),
        "{} health requests answered in 5 s",
        load.answered
    );
    let least = hz * WINDOW.as_secs_f64() * 0.95;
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
    assert_eq!(load.received.len(), CLIENTS);
    for (k, &got) in load.received.iter().enumerate() {
        assert!(
            got as f64 >= 0.9 * load.published as f64,
            "client {k} got {got} of {}",
            load.published
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_clients_and_fifty_requests_a_second_keep_the_stream_at_the_frame_rate() {
    let _alone = ONE_AT_A_TIME.lock().await;
    let server = Server::start("load", &[]);
    // Let the replay settle (first frames, the estimator's warm start).
    tokio::time::sleep(Duration::from_secs(2)).await;
    // The replay is 30 Hz: at least 25 frames a second under the load.
    assert_kept(&load_on(&server).await, 25.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_longest_rig_scenario_keeps_its_rate_under_the_same_load() {
    let _alone = ONE_AT_A_TIME.lock().await;
    // aa (the aortic arch) inserts the most catheter: the longest shapes to
    // fit and estimate, the largest snapshots to send.
    let server = Server::start("load_rig", &["--rig", "aa"]);
    // Past the approach, into the vessels: the catheter seen at length.
    tokio::time::sleep(Duration::from_secs(6)).await;
    // The rig's own rate falls as the catheter lengthens (and a debug
    // build estimates a long catheter below 30 Hz): the loaded window is
    // held to the rate one quiet reader sees just before and just after
    // it, not to a fixed figure.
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
    assert_kept(&loaded, (0.9 * quiet_hz).min(25.0));
}
