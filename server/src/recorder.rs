//! Records the live pipeline's frames into the running session: the
//! pipeline hands each frame over a bounded channel (never blocking the
//! live path: a full channel drops the frame and counts it), and one writer
//! thread with its own connection commits them every [`COMMIT_INTERVAL`],
//! so a server killed mid-session loses at most that much.

use crate::store::sessions::FrameRow;
use crate::store::Store;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How often the writer commits what it holds.
pub const COMMIT_INTERVAL: Duration = Duration::from_millis(500);

/// Frames the channel holds before it drops (30 s at 30 Hz).
const CHANNEL_FRAMES: usize = 900;

enum Message {
    Frame(i64, FrameRow),
    /// Commit now, then say so.
    Flush(mpsc::Sender<()>),
}

/// The pipeline's and the API's handle on the recording.
#[derive(Clone)]
pub struct Recorder {
    tx: SyncSender<Message>,
    /// The session recording and when it started.
    active: Arc<Mutex<Option<(i64, Instant)>>>,
    dropped: Arc<AtomicU64>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("active", &self.active())
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Starts the writer on its own connection to the store at `path`.
    pub fn spawn(path: &Path) -> crate::error::Result<Recorder> {
        let store = Store::open(path).map_err(|e| e.to_string())?;
        let (tx, rx) = mpsc::sync_channel(CHANNEL_FRAMES);
        std::thread::Builder::new()
            .name("session-writer".into())
            .spawn(move || write_loop(store, rx))
            .map_err(|e| format!("cannot start the session writer: {e}"))?;
        Ok(Recorder {
            tx,
            active: Arc::default(),
            dropped: Arc::default(),
        })
    }

    /// From now on frames go to session `id`.
    pub fn begin(&self, id: i64) {
        *self.active.lock().expect("recorder lock") = Some((id, Instant::now()));
    }

    /// Stops recording and waits until the writer has committed every frame
    /// handed to it.
    pub fn end(&self) {
        *self.active.lock().expect("recorder lock") = None;
        self.flush();
    }

    /// Waits until everything handed over so far is committed.
    pub fn flush(&self) {
        let (done_tx, done_rx) = mpsc::channel();
        if self.tx.send(Message::Flush(done_tx)).is_ok() {
            let _ = done_rx.recv_timeout(Duration::from_secs(10));
        }
    }

    /// The session recording and seconds since its start, if one is.
    pub fn active(&self) -> Option<(i64, f64)> {
        self.active
            .lock()
            .expect("recorder lock")
            .map(|(id, started)| (id, started.elapsed().as_secs_f64()))
    }

    /// Hands a frame (made by `row` from the seconds since the session's
    /// start) to the writer if a session records; never waits on the writer.
    /// The session lock is held through the hand-over, so every frame of a
    /// session is in the channel before [`Self::end`]'s flush.
    pub fn record(&self, row: impl FnOnce(f64) -> FrameRow) {
        let active = self.active.lock().expect("recorder lock");
        let Some((id, started)) = *active else {
            return;
        };
        let sent = self
            .tx
            .try_send(Message::Frame(id, row(started.elapsed().as_secs_f64())));
        drop(active);
        if sent.is_err() {
            let dropped = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
            if dropped.is_power_of_two() {
                tracing::warn!("session writer behind: {dropped} frames not recorded");
            }
        }
    }
}

fn write_loop(mut store: Store, rx: Receiver<Message>) {
    let mut pending: Vec<(i64, FrameRow)> = Vec::new();
    let mut last_commit = Instant::now();
    loop {
        let message = rx.recv_timeout(COMMIT_INTERVAL);
        let mut flushed = None;
        match message {
            Ok(Message::Frame(id, row)) => pending.push((id, row)),
            Ok(Message::Flush(done)) => flushed = Some(done),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                commit(&mut store, &mut pending);
                return;
            }
        }
        if flushed.is_some() || last_commit.elapsed() >= COMMIT_INTERVAL {
            commit(&mut store, &mut pending);
            last_commit = Instant::now();
        }
        if let Some(done) = flushed {
            let _ = done.send(());
        }
    }
}

/// Commits the pending frames, session by session.
fn commit(store: &mut Store, pending: &mut Vec<(i64, FrameRow)>) {
    while let Some(&(id, _)) = pending.first() {
        let split = pending
            .iter()
            .position(|(s, _)| *s != id)
            .unwrap_or(pending.len());
        let rows: Vec<FrameRow> = pending.drain(..split).map(|(_, r)| r).collect();
        if let Err(e) = store.insert_frames(id, &rows) {
            tracing::error!("{} frames of session {id} not recorded: {e}", rows.len());
        }
    }
}
