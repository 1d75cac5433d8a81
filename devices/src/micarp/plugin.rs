//! The MiCarp device plugin: receives the boards' datagrams ([`super::wire`])
//! on a UDP socket, rejects what must not move the robot, pairs the two
//! boards by time and feeds the rotation tracker.
//!
//! Rejected (counted, the health's error count): malformed datagrams (length,
//! magic, version, checksum), duplicates (a sequence number seen already),
//! out-of-order ones (older sequence number), and stale ones (more than
//! [`STALE_US`] behind the other board). A board sample with no partner
//! within [`PAIRING_US`] is dropped. False zero samples pass through and the
//! tracker rejects them (they are well-formed datagrams).

use super::calibration::MicarpCalibration;
use super::rotation::{AngleSample, RotationTracker};
use super::wire::{BoardSample, WireError};
use crate::health::DeviceHealth;
use crate::input::ImuSample;
use protocol::DeviceKind;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::watch;

/// The two boards' samples pair when their times differ by at most this, us
/// (0.6 of the 150 Hz period).
pub const PAIRING_US: u64 = 4_000;
/// A sample this far behind the other board's newest is stale, us.
pub const STALE_US: u64 = 50_000;
/// Device id of the plugin.
pub const MICARP_ID: &str = "micarp";

/// Why a datagram was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    Malformed(WireError),
    Duplicate,
    OutOfOrder,
    Stale,
}

/// Refused datagrams in a row after which the plugin backs off for
/// [`FLOOD_BACKOFF`] (its health reports the fault meanwhile).
const FLOOD_DATAGRAMS: u32 = 256;
const FLOOD_BACKOFF: Duration = Duration::from_millis(50);

/// Counts of what the receiver refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReceiverStats {
    pub paired: u64,
    pub malformed: u64,
    pub duplicate: u64,
    pub out_of_order: u64,
    pub stale: u64,
    pub unpaired: u64,
}

/// Sequence checks, clock unwrapping and pairing of the two boards.
#[derive(Debug, Default)]
pub struct Pairing {
    last_seq: [Option<u32>; 2],
    /// Unwrapped board time of the newest accepted sample, us.
    newest_us: [Option<u64>; 2],
    pending: [Option<(u64, BoardSample)>; 2],
    pub stats: ReceiverStats,
}

impl Pairing {
    /// Takes one datagram; returns a paired sample when one completes.
    pub fn accept(&mut self, bytes: &[u8]) -> Result<Option<ImuSample>, Rejected> {
        let sample = BoardSample::decode(bytes).map_err(|e| {
            self.stats.malformed += 1;
            Rejected::Malformed(e)
        })?;
        let b = (sample.board - 1) as usize;
        if let Some(last) = self.last_seq[b] {
            let ahead = sample.seq.wrapping_sub(last) as i32;
            if ahead == 0 {
                self.stats.duplicate += 1;
                return Err(Rejected::Duplicate);
            }
            if ahead < 0 {
                self.stats.out_of_order += 1;
                return Err(Rejected::OutOfOrder);
            }
        }
        // Unwrap the 32-bit microsecond clock against this board's newest.
        let time = match self.newest_us[b] {
            None => sample.time_us as u64,
            Some(newest) => {
                let delta = sample.time_us.wrapping_sub(newest as u32) as i32 as i64;
                (newest as i64 + delta).max(0) as u64
            }
        };
        if let Some(other) = self.newest_us[1 - b] {
            if other > time + STALE_US {
                self.stats.stale += 1;
                return Err(Rejected::Stale);
            }
        }
        self.last_seq[b] = Some(sample.seq);
        self.newest_us[b] = Some(time.max(self.newest_us[b].unwrap_or(0)));
        if let Some((t_other, _)) = self.pending[1 - b] {
            if t_other + PAIRING_US < time {
                self.pending[1 - b] = None;
                self.stats.unpaired += 1;
            }
        }
        if self.pending[b].replace((time, sample)).is_some() {
            self.stats.unpaired += 1;
        }
        match (self.pending[0], self.pending[1]) {
            (Some((t1, s1)), Some((t2, s2))) if t1.abs_diff(t2) <= PAIRING_US => {
                self.pending = [None, None];
                self.stats.paired += 1;
                let f = |v: [f32; 3]| v.map(f64::from);
                Ok(Some(ImuSample {
                    t_s: t1 as f64 * 1e-6,
                    a1_g: f(s1.accel_g),
                    a2_g: f(s2.accel_g),
                    w1_rad_s: s1.gyro_rad_s.map(f),
                    w2_rad_s: s2.gyro_rad_s.map(f),
                    pressure_v: s1.pressure_mv as f64 * 1e-3,
                }))
            }
            _ => Ok(None),
        }
    }
}

/// MiCarp on a UDP socket.
pub struct MicarpPlugin {
    socket: UdpSocket,
    tracker: RotationTracker,
    health: Arc<DeviceHealth>,
    stats: Arc<Mutex<ReceiverStats>>,
}

impl MicarpPlugin {
    /// Binds the socket (port 0 picks one) for a calibrated wristband.
    pub async fn bind(
        addr: std::net::SocketAddr,
        calibration: &MicarpCalibration,
    ) -> std::io::Result<MicarpPlugin> {
        let socket = UdpSocket::bind(addr).await?;
        let local = socket.local_addr()?;
        Ok(MicarpPlugin {
            socket,
            tracker: RotationTracker::new(calibration),
            health: DeviceHealth::new(
                MICARP_ID,
                DeviceKind::WristSensor,
                &format!("MiCarp wrist sensor, UDP {local}"),
                Duration::from_millis(500),
            ),
            stats: Arc::default(),
        })
    }

    pub fn local_addr(&self) -> std::io::Result<std::net::SocketAddr> {
        self.socket.local_addr()
    }

    pub fn health(&self) -> Arc<DeviceHealth> {
        self.health.clone()
    }

    /// Counts of paired and refused datagrams, shared with the running task.
    pub fn stats(&self) -> Arc<Mutex<ReceiverStats>> {
        self.stats.clone()
    }

    /// Receives until every receiver of `out` is gone, publishing the newest
    /// angle sample.
    pub async fn run(mut self, out: watch::Sender<Option<AngleSample>>) {
        let mut pairing = Pairing::default();
        let mut buffer = [0u8; 512];
        let mut refused_in_a_row = 0u32;
        while !out.is_closed() {
            if refused_in_a_row >= FLOOD_DATAGRAMS {
                // A flood of garbage: back off (the kernel drops what
                // arrives meanwhile) so that it costs the server little.
                refused_in_a_row = 0;
                tokio::time::sleep(FLOOD_BACKOFF).await;
            }
            let received = tokio::time::timeout(
                Duration::from_millis(200),
                self.socket.recv_from(&mut buffer),
            )
            .await;
            let Ok(Ok((n, _))) = received else { continue };
            match pairing.accept(&buffer[..n]) {
                Ok(Some(sample)) => {
                    refused_in_a_row = 0;
                    let angle = self.tracker.update(&sample);
                    self.health.record_sample(Instant::now());
                    out.send_replace(Some(angle));
                }
                Ok(None) => refused_in_a_row = 0,
                Err(reason @ Rejected::Malformed(_)) => {
                    refused_in_a_row += 1;
                    self.health
                        .record_error(format!("datagram refused: {reason:?}"));
                }
                Err(reason) => self
                    .health
                    .record_discard(format!("datagram not used: {reason:?}")),
            }
            *self.stats.lock().unwrap_or_else(|p| p.into_inner()) = pairing.stats;
        }
    }
}
