//! Load on a running `serve`: websocket readers at full rate and a REST
//! client at a fixed request rate, over real loopback sockets. Shared by
//! `bench soak` and the end-to-end load tests, so both load alike.

use crate::http_client;
use futures_util::StreamExt;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// What the clients saw in one window of load.
#[derive(Debug, Clone, Default)]
pub struct Load {
    /// Snapshots published in the window (the widest `seq` span a client saw).
    pub published: u64,
    /// Snapshots each websocket client received.
    pub received: Vec<u64>,
    /// Distinct camera frames the snapshots showed (the most any client saw).
    pub frames: u64,
    /// Distinct camera frames each websocket client saw (a snapshot that
    /// only refreshes the devices' state may be skipped for a newer one).
    pub frames_received: Vec<u64>,
    /// The longest any websocket client waited between two snapshots, s.
    pub longest_gap_s: f64,
    /// REST requests answered 200.
    pub answered: usize,
    /// REST requests that failed or were not 200: status or error.
    pub failed: Vec<String>,
    /// Clients whose `seq` went backwards or that could not connect.
    pub broken: Vec<String>,
}

/// The integer after `"key":` in a snapshot's JSON, read without a full
/// parse (twenty full parses would load the client, not the server).
pub fn integer_after(text: &str, key: &str) -> Option<u64> {
    let at = text.find(&format!("\"{key}\":"))? + key.len() + 3;
    text[at..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect::<String>()
        .parse()
        .ok()
}

/// What one websocket client saw: each snapshot's `seq`, the distinct
/// frames shown, the longest wait between two snapshots (s).
type Seen = (Vec<u64>, u64, f64);

/// One websocket client reading `url` until `deadline`.
async fn read_stream(url: String, deadline: Instant) -> Result<Seen, String> {
    let (mut socket, _) = tokio_tungstenite::connect_async(url)
        .await
        .map_err(|e| format!("websocket: {e}"))?;
    let (mut seqs, mut frames) = (Vec::new(), Vec::new());
    let (mut last, mut longest_gap_s) = (Instant::now(), 0.0f64);
    while let Ok(Some(Ok(message))) = tokio::time::timeout_at(deadline.into(), socket.next()).await
    {
        if let Message::Text(text) = message {
            longest_gap_s = longest_gap_s.max(last.elapsed().as_secs_f64());
            last = Instant::now();
            seqs.extend(integer_after(&text[..text.len().min(200)], "seq"));
            frames.extend(integer_after(&text, "frame_count"));
        }
    }
    frames.dedup();
    Ok((seqs, frames.len() as u64, longest_gap_s))
}

/// GETs `path` every `period` until `deadline`: answered, and what failed.
async fn rest_at(
    addr: SocketAddr,
    path: String,
    period: Duration,
    deadline: Instant,
) -> (usize, Vec<String>) {
    let mut tick = tokio::time::interval(period);
    let (mut answered, mut failed) = (0, Vec::new());
    while Instant::now() < deadline {
        tick.tick().await;
        match http_client::get(addr, &path).await {
            Ok(r) if r.status == 200 => answered += 1,
            Ok(r) => failed.push(r.status.to_string()),
            Err(e) => failed.push(e.to_string()),
        }
    }
    (answered, failed)
}

/// Runs `clients` websocket readers of `stream_url` and a client GETting
/// `rest_path` at `requests_per_s` against `addr` for `window`.
pub async fn under_load(
    stream_url: &str,
    addr: SocketAddr,
    rest_path: &str,
    clients: usize,
    requests_per_s: f64,
    window: Duration,
) -> Load {
    let deadline = Instant::now() + window;
    let readers: Vec<_> = (0..clients)
        .map(|_| tokio::spawn(read_stream(stream_url.to_string(), deadline)))
        .collect();
    let rest = tokio::spawn(rest_at(
        addr,
        rest_path.to_string(),
        Duration::from_secs_f64(1.0 / requests_per_s),
        deadline,
    ));
    let mut load = Load::default();
    (load.answered, load.failed) = rest.await.unwrap_or((0, vec!["REST task panicked".into()]));
    for (k, reader) in readers.into_iter().enumerate() {
        match reader.await {
            Ok(Ok((seqs, frames, longest_gap_s))) => {
                load.longest_gap_s = load.longest_gap_s.max(longest_gap_s);
                if !seqs.windows(2).all(|p| p[1] > p[0]) {
                    load.broken.push(format!("client {k}: seq went backwards"));
                }
                if let (Some(first), Some(last)) = (seqs.first(), seqs.last()) {
                    load.published = load.published.max(last.saturating_sub(*first) + 1);
                }
                load.frames = load.frames.max(frames);
                load.frames_received.push(frames);
                load.received.push(seqs.len() as u64);
            }
            Ok(Err(e)) => load.broken.push(format!("client {k}: {e}")),
            Err(e) => load.broken.push(format!("client {k}: {e}")),
        }
    }
    load
}

/// One frame's (frame count, rendered, reference) insertion force, N, from
/// a snapshot: the newest sample of each series when both are of that
/// frame (the plotted estimate series is the force rendered in the hand).
pub fn rendered_against_reference(snapshot: &protocol::Snapshot) -> Option<(u64, f64, f64)> {
    let newest = |source: protocol::ForceSource| {
        snapshot
            .forces
            .iter()
            .find(|s| s.source == source)
            .and_then(|s| s.samples.last().copied())
    };
    let (estimate, reference) = (
        newest(protocol::ForceSource::Estimate)?,
        newest(protocol::ForceSource::Reference)?,
    );
    let frame = snapshot.shape.as_ref()?.frame_count;
    ((estimate.t_s - reference.t_s).abs() < 1e-9).then_some((
        frame,
        estimate.insertion_force_n,
        reference.insertion_force_n,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integers_are_read_after_their_key_and_only_there() {
        let text = r#"{"schema":3,"seq":1234,"shape":{"frame_count":77}}"#;
        assert_eq!(integer_after(text, "seq"), Some(1234));
        assert_eq!(integer_after(text, "frame_count"), Some(77));
        assert_eq!(integer_after(text, "count"), None);
        assert_eq!(integer_after(r#"{"seq":null}"#, "seq"), None);
    }
}
