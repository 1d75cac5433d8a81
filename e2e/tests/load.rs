//! A bounded loopback load test: twenty websocket clients reading at full
//! rate and a REST client at 50 requests a second, on the sample replay
//! (30 Hz): the pipeline keeps publishing at the frames' rate, every client
//! gets nearly every snapshot, every request is answered.

use e2e::{http, Server};
use futures_util::StreamExt;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// The snapshot's `seq`, read from the head of its JSON (the full parse of
/// twenty streams would load the test, not the server).
fn seq_of(text: &str) -> Option<u64> {
    let head = &text[..text.len().min(200)];
    let at = head.find("\"seq\":")? + 6;
    head[at..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect::<String>()
        .parse()
        .ok()
}

const CLIENTS: usize = 20;
const WINDOW: Duration = Duration::from_secs(5);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_clients_and_fifty_requests_a_second_keep_the_stream_at_the_frame_rate() {
    let server = Server::start("load", &[]);
    let url = server.ws_url(protocol::STREAM_PATH);
    // Let the replay settle (first frames, the estimator's warm start).
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut clients = Vec::new();
    for _ in 0..CLIENTS {
        let url = url.clone();
        clients.push(tokio::spawn(async move {
            let (mut socket, _) = tokio_tungstenite::connect_async(url)
                .await
                .expect("websocket");
            let deadline = Instant::now() + WINDOW;
            let mut seqs = Vec::new();
            while let Ok(Some(Ok(message))) =
                tokio::time::timeout_at(deadline.into(), socket.next()).await
            {
                if let Message::Text(text) = message {
                    seqs.extend(seq_of(&text));
                }
            }
            seqs
        }));
    }
    let addr = server.addr;
    let rest = tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        let deadline = Instant::now() + WINDOW;
        let (mut answered, mut failed) = (0, Vec::new());
        while Instant::now() < deadline {
            tick.tick().await;
            match http::get(addr, protocol::HEALTH_PATH).await {
                Ok(r) if r.status == 200 => answered += 1,
                Ok(r) => failed.push(r.status.to_string()),
                Err(e) => failed.push(e.to_string()),
            }
        }
        (answered, failed)
    });
    let (answered, failed) = rest.await.unwrap();
    assert!(failed.is_empty(), "REST failures under load: {failed:?}");
    assert!(
        answered >= 200,
        "{answered} health requests answered in 5 s"
    );
    let mut published = 0;
    let mut received = Vec::new();
    for client in clients {
        let seqs = client.await.unwrap();
        assert!(seqs.windows(2).all(|p| p[1] > p[0]), "seq must increase");
        let span = seqs.last().unwrap() - seqs.first().unwrap() + 1;
        published = published.max(span);
        received.push(seqs.len() as u64);
    }
    eprintln!(
        "under load: {published} snapshots published in {WINDOW:?}, clients got {}-{}, {answered} requests answered",
        received.iter().min().unwrap(),
        received.iter().max().unwrap()
    );
    // The replay is 30 Hz: at least 25 published a second under the load.
    assert!(
        published as f64 >= 25.0 * WINDOW.as_secs_f64() * 0.95,
        "{published} snapshots published in 5 s"
    );
    for (k, &got) in received.iter().enumerate() {
        assert!(
            got as f64 >= 0.9 * published as f64,
            "client {k} got {got} of {published}"
        );
    }
}
