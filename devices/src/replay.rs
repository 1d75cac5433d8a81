//! Shape sensor that replays a recorded frames file at its own timestamps,
//! looping, optionally with the matching ground-truth file as a reference
//! force sensor.

use crate::health::DeviceHealth;
use crate::input::{self, Frame, InputError, TruthRecord};
use protocol::{DeviceKind, DeviceStatus};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Interval assumed after the last frame of a file with a single frame (the
/// thesis cameras' 30 Hz).
const SINGLE_FRAME_INTERVAL_S: f64 = 1.0 / 30.0;

/// If the replay falls this far behind its schedule (a suspended machine, an
/// overloaded core), it restarts its clock instead of bursting to catch up.
const MAX_LAG: Duration = Duration::from_millis(500);

/// One delivered frame.
#[derive(Debug, Clone)]
pub struct Reading {
    /// Id of the shape-sensor plugin.
    pub source_id: &'static str,
    pub frame: Arc<Frame>,
    /// The ground truth recorded with this frame, when a truth file was given.
    pub reference: Option<TruthRecord>,
    /// Frames delivered so far, from 1.
    pub frame_count: u64,
    /// When the frame was delivered.
    pub delivered_at: Instant,
    /// When its images were captured (the sensing before delivery:
    /// segmentation and triangulation; a replayed frame's is its delivery).
    pub captured_at: Instant,
    /// Camera previews made with this frame (a camera sensor makes them
    /// about once a second; None otherwise).
    pub previews: Option<Arc<Vec<protocol::CameraPreview>>>,
}

/// Device id of the replayed shape sensor.
pub const REPLAY_ID: &str = "replay";
/// Device id of the replayed reference force sensor.
pub const REFERENCE_ID: &str = "reference-replay";

/// A recorded insertion, validated and ready to replay.
#[derive(Debug)]
pub struct FrameReplay {
    frames: Vec<Arc<Frame>>,
    truth: Option<Vec<TruthRecord>>,
    loop_period_s: f64,
    shape_health: Arc<DeviceHealth>,
    reference_health: Option<Arc<DeviceHealth>>,
    controls: ReplayControls,
}

impl FrameReplay {
    /// Loads and validates a frames file and, optionally, its ground truth.
    pub fn load(frames_path: &Path, truth_path: Option<&Path>) -> Result<FrameReplay, InputError> {
        let frames_name = frames_path.display().to_string();
        let frames = input::parse_frames(&frames_name, &input::read_file(frames_path)?)?;
        let truth = match truth_path {
            Some(path) => {
                let name = path.display().to_string();
                Some((
                    name.clone(),
                    input::parse_truth(&name, &input::read_file(path)?)?,
                ))
            }
            None => None,
        };
        FrameReplay::new(&frames_name, frames, truth)
    }

    /// Builds a replay from parsed frames and `(file name, records)` of truth;
    /// the truth must have one record per frame with the same timestamps.
    pub fn new(
        frames_name: &str,
        frames: Vec<Frame>,
        truth: Option<(String, Vec<TruthRecord>)>,
    ) -> Result<FrameReplay, InputError> {
        if let Some((truth_name, records)) = &truth {
            if records.len() != frames.len() {
                return Err(InputError {
                    file: truth_name.clone(),
                    line: None,
                    field: None,
                    problem: format!(
                        "has {} records but {frames_name} has {} frames",
                        records.len(),
                        frames.len()
                    ),
                });
            }
            for (k, (record, frame)) in records.iter().zip(&frames).enumerate() {
                if (record.t_s - frame.t_s).abs() > 1e-6 {
                    return Err(InputError {
                        file: truth_name.clone(),
                        line: Some(k + 1),
                        field: Some("t".into()),
                        problem: format!(
                            "{} s does not match frame {} of {frames_name} at {} s",
                            record.t_s,
                            k + 1,
                            frame.t_s
                        ),
                    });
                }
            }
        }
        let loop_period_s = loop_period_s(&frames);
        let shape_health = DeviceHealth::new(
            REPLAY_ID,
            DeviceKind::ShapeSensor,
            &format!("frames replay: {frames_name}"),
            Duration::from_secs(1),
        );
        let reference_health = truth.as_ref().map(|(name, _)| {
            DeviceHealth::new(
                REFERENCE_ID,
                DeviceKind::ForceSensor,
                &format!("reference force (recorded ground truth): {name}"),
                Duration::from_secs(1),
            )
        });
        Ok(FrameReplay {
            controls: ReplayControls::new(loop_period_s),
            frames: frames.into_iter().map(Arc::new).collect(),
            truth: truth.map(|(_, records)| records),
            loop_period_s,
            shape_health,
            reference_health,
        })
    }

    /// Duration of one pass through the file, s.
    pub fn loop_period_s(&self) -> f64 {
        self.loop_period_s
    }

    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// Health of the devices this replay provides (shape, then reference).
    pub fn health(&self) -> Vec<Arc<DeviceHealth>> {
        std::iter::once(self.shape_health.clone())
            .chain(self.reference_health.clone())
            .collect()
    }

    /// A handle on the replay's speed, pause and seek, and its playhead.
    pub fn controls(&self) -> ReplayControls {
        self.controls.clone()
    }

    /// Delivers the frames at their timestamps into `out` (scaled by the
    /// speed, paused, moved by a seek: [`ReplayControls`]), looping, until
    /// every receiver is gone. Only the latest frame is kept: a slow
    /// consumer drops frames, it never queues them.
    pub async fn run(self, out: watch::Sender<Option<Reading>>) {
        let t0 = self.frames[0].t_s;
        let offset = |k: usize| self.frames[k].t_s - t0;
        let mut settings_rx = self.controls.settings.subscribe();
        let mut settings = *settings_rx.borrow_and_update();
        // The playhead: `base_s` into the pass at `clock`, advancing at the
        // speed while playing (it goes negative by a pass at each loop, so
        // the first frame of the next pass is due one period on).
        let (mut base_s, mut clock) = (0.0, Instant::now());
        let position = |base_s: f64, clock: Instant, settings: &PlaySettings| {
            base_s
                + f64::from(u8::from(settings.playing))
                    * settings.speed
                    * clock.elapsed().as_secs_f64()
        };
        let mut frame_count = 0u64;
        let mut k = 0;
        for health in self.health() {
            health.set_status(DeviceStatus::Connecting, "");
        }
        loop {
            let far = Instant::now() + Duration::from_secs(3600);
            let mut deadline = if settings.playing {
                clock + Duration::from_secs_f64(((offset(k) - base_s) / settings.speed).max(0.0))
            } else {
                far
            };
            let now = Instant::now();
            if settings.playing && now > deadline + MAX_LAG {
                tracing::warn!(
                    lag_ms = (now - deadline).as_secs_f64() * 1e3,
                    "replay fell behind its schedule; restarting its clock"
                );
                (base_s, clock, deadline) = (offset(k), now, now);
            }
            tokio::select! {
                _ = tokio::time::sleep_until(deadline.into()) => {
                    frame_count += 1;
                    let delivered_at = Instant::now();
                    let reference = self.truth.as_ref().map(|records| records[k].clone());
                    out.send_replace(Some(Reading {
                        source_id: REPLAY_ID,
                        frame: self.frames[k].clone(),
                        reference,
                        frame_count,
                        delivered_at,
                        captured_at: delivered_at,
                        previews: None,
                    }));
                    self.controls.set_position(offset(k));
                    self.shape_health.record_sample(delivered_at);
                    if let Some(health) = &self.reference_health {
                        health.record_sample(delivered_at);
                    }
                    k += 1;
                    if k == self.frames.len() {
                        k = 0;
                        base_s -= self.loop_period_s;
                    }
                    if out.is_closed() {
                        return;
                    }
                }
                changed = settings_rx.changed() => {
                    if changed.is_err() {
                        return;
                    }
                    let next = *settings_rx.borrow_and_update();
                    base_s = if next.seek_count != settings.seek_count {
                        let to = next.seek_s.clamp(0.0, self.loop_period_s);
                        k = (0..self.frames.len())
                            .find(|&j| offset(j) >= to - 1e-9)
                            .unwrap_or(0);
                        self.controls.set_position(to);
                        to
                    } else {
                        position(base_s, clock, &settings)
                    };
                    clock = Instant::now();
                    settings = next;
                    for health in self.health() {
                        health.set_paused(!settings.playing);
                    }
                    if out.is_closed() {
                        return;
                    }
                }
            }
        }
    }
}

/// How a replay plays: its speed and pause, and seeks (each a new count
/// with its target).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaySettings {
    /// Recorded seconds per second, within [`SPEED_RANGE`].
    pub speed: f64,
    pub playing: bool,
    pub seek_count: u64,
    /// Where the latest seek moved the playhead, s from the first frame.
    pub seek_s: f64,
}

/// The speeds a replay plays at, recorded seconds per second.
pub const SPEED_RANGE: (f64, f64) = (0.1, 10.0);

/// A handle on a replay: change its speed, pause it, seek; read its
/// playhead.
#[derive(Debug, Clone)]
pub struct ReplayControls {
    settings: Arc<watch::Sender<PlaySettings>>,
    position_bits: Arc<std::sync::atomic::AtomicU64>,
    /// One pass, s.
    pub duration_s: f64,
}

impl ReplayControls {
    fn new(duration_s: f64) -> ReplayControls {
        ReplayControls {
            settings: Arc::new(
                watch::channel(PlaySettings {
                    speed: 1.0,
                    playing: true,
                    seek_count: 0,
                    seek_s: 0.0,
                })
                .0,
            ),
            position_bits: Arc::new(std::sync::atomic::AtomicU64::new(0f64.to_bits())),
            duration_s,
        }
    }

    pub fn settings(&self) -> PlaySettings {
        *self.settings.borrow()
    }

    /// The newest frame shown, s from the first frame.
    pub fn position_s(&self) -> f64 {
        f64::from_bits(
            self.position_bits
                .load(std::sync::atomic::Ordering::Relaxed),
        )
    }

    fn set_position(&self, s: f64) {
        self.position_bits
            .store(s.to_bits(), std::sync::atomic::Ordering::Relaxed);
    }

    /// Plays at `speed` (clamped to [`SPEED_RANGE`]).
    pub fn set_speed(&self, speed: f64) {
        let speed = speed.clamp(SPEED_RANGE.0, SPEED_RANGE.1);
        self.settings.send_modify(|s| s.speed = speed);
    }

    pub fn set_playing(&self, playing: bool) {
        self.settings.send_modify(|s| s.playing = playing);
    }

    /// Moves the playhead to `s` (clamped to the pass).
    pub fn seek(&self, s: f64) {
        let s = s.clamp(0.0, self.duration_s);
        self.settings.send_modify(|p| {
            p.seek_count += 1;
            p.seek_s = s;
        });
    }
}

/// Span of the timestamps plus one typical (median) frame interval, so that
/// the last frame is shown as long as the others before the loop restarts.
fn loop_period_s(frames: &[Frame]) -> f64 {
    let mut intervals: Vec<f64> = frames.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
    if intervals.is_empty() {
        return SINGLE_FRAME_INTERVAL_S;
    }
    intervals.sort_by(f64::total_cmp);
    let median = intervals[intervals.len() / 2];
    frames[frames.len() - 1].t_s - frames[0].t_s + median
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(t_s: f64) -> Frame {
        Frame {
            t_s,
            points_mm: vec![[0.0, 0.0, 0.0], [t_s, 1.0, 0.0]],
            inserted_length_mm: None,
            tip_moment_nmm: None,
        }
    }

    fn truth(t_s: f64) -> TruthRecord {
        TruthRecord {
            t_s,
            insertion_force_n: t_s,
            base_force_n: [t_s, 0.0, 0.0],
            axial_force_n: t_s,
        }
    }

    #[test]
    fn truth_must_pair_with_the_frames() {
        let frames = vec![frame(0.0), frame(0.1)];
        let short = FrameReplay::new("f", frames.clone(), Some(("g".into(), vec![truth(0.0)])));
        assert_eq!(
            short.unwrap_err().to_string(),
            "g: has 1 records but f has 2 frames"
        );
        let shifted = FrameReplay::new(
            "f",
            frames,
            Some(("g".into(), vec![truth(0.0), truth(0.2)])),
        );
        assert_eq!(
            shifted.unwrap_err().to_string(),
            "g:2: field `t`: 0.2 s does not match frame 2 of f at 0.1 s"
        );
    }

    /// Twice the speed delivers the frames in half the time; a pause
    /// delivers nothing; a seek goes on from the frame at its target.
    #[tokio::test]
    async fn speed_pause_and_seek_move_the_playhead() {
        let frames: Vec<Frame> = (0..50).map(|k| frame(k as f64 * 0.02)).collect();
        let replay = FrameReplay::new("f", frames, None).unwrap();
        let controls = replay.controls();
        controls.set_speed(2.0);
        let (tx, mut rx) = watch::channel(None);
        let task = tokio::spawn(replay.run(tx));
        let start = Instant::now();
        let mut last = 0.0;
        while last < 0.4 - 1e-9 {
            rx.changed().await.unwrap();
            last = rx.borrow_and_update().as_ref().unwrap().frame.t_s;
        }
        let elapsed = start.elapsed().as_secs_f64();
        assert!(
            (0.19..0.35).contains(&elapsed),
            "0.4 s of frames took {elapsed} s at speed 2"
        );
        controls.set_playing(false);
        tokio::time::sleep(Duration::from_millis(50)).await;
        let paused_at = rx.borrow_and_update().as_ref().unwrap().frame_count;
        tokio::time::sleep(Duration::from_millis(200)).await;
        assert_eq!(
            rx.borrow().as_ref().unwrap().frame_count,
            paused_at,
            "paused"
        );
        controls.seek(0.8);
        controls.set_playing(true);
        rx.changed().await.unwrap();
        let t = rx.borrow_and_update().as_ref().unwrap().frame.t_s;
        assert!((t - 0.8).abs() < 1e-9, "after the seek: frame at {t} s");
        assert!((controls.position_s() - 0.8).abs() < 0.05);
        drop(rx);
        task.await.unwrap();
    }

    #[test]
    fn loop_period_adds_one_median_interval() {
        let frames = vec![frame(0.0), frame(0.1), frame(0.2), frame(0.5)];
        assert!((loop_period_s(&frames) - 0.6).abs() < 1e-12);
        assert!((loop_period_s(&frames[..1]) - SINGLE_FRAME_INTERVAL_S).abs() < 1e-12);
    }

    #[tokio::test]
    async fn replays_at_the_file_timestamps_and_loops_with_truth() {
        // 5 frames 20 ms apart: a pass lasts 100 ms.
        let frames: Vec<Frame> = (0..5).map(|k| frame(k as f64 * 0.02)).collect();
        let records = (0..5).map(|k| truth(k as f64 * 0.02)).collect();
        let replay = FrameReplay::new("f", frames, Some(("g".into(), records))).unwrap();
        let health = replay.health();
        let (tx, mut rx) = watch::channel(None);
        let task = tokio::spawn(replay.run(tx));
        let start = Instant::now();
        let mut seen = Vec::new();
        while seen.len() < 12 {
            rx.changed().await.unwrap();
            let reading = rx.borrow_and_update().clone().unwrap();
            seen.push((
                reading.frame_count,
                reading.frame.t_s,
                reading.reference.unwrap().t_s,
                reading.delivered_at,
            ));
        }
        drop(rx);
        task.await.unwrap();
        // Frame times cycle 0, 0.02, ..., 0.08, 0, ... and truth stays paired.
        // A slow reader may skip frames (latest-only), so check each reading
        // against its own count: frame times cycle 0, 0.02, ..., 0.08, 0, ...
        // and the truth stays paired with its frame.
        for pair in seen.windows(2) {
            assert!(pair[1].0 > pair[0].0, "frame counts must increase");
        }
        for (count, t, truth_t, delivered_at) in &seen {
            let k = count - 1;
            assert!(
                (t - (k % 5) as f64 * 0.02).abs() < 1e-12,
                "frame {count} at t = {t}"
            );
            assert_eq!(t, truth_t);
            // Frame k is due k * 20 ms after the start, never earlier.
            let elapsed = delivered_at.duration_since(start).as_secs_f64();
            assert!(
                elapsed >= k as f64 * 0.02 - 1e-4,
                "frame {count} delivered early: {elapsed} s"
            );
        }
        assert_eq!(health.len(), 2);
        assert!(health[0].state(Instant::now()).sample_count >= seen.last().unwrap().0);
    }

    #[test]
    fn load_names_the_missing_file() {
        let err = FrameReplay::load(Path::new("/no/such/frames.jsonl"), None).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("/no/such/frames.jsonl: cannot read"),
            "{err}"
        );
    }
}
