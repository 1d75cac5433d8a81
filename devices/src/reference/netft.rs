//! The reference force sensor as an ATI Net F/T (e.g. with the Mini40 the
//! thesis mounted under its phantom) over its Raw Data Transfer (RDT)
//! protocol: UDP port 49152, big-endian. The host sends an 8-byte request
//! (`0x1234`, command, sample count: 0x0002 = stream in real time, 0 samples
//! = forever; 0x0000 = stop); the sensor answers with 36-byte records
//! (`rdt_sequence`, `ft_sequence`, `status`, then Fx Fy Fz Tx Ty Tz as i32
//! counts; counts per N and per N*m come from the sensor's calibration,
//! 1,000,000 by default on the Net F/T).

use crate::health::DeviceHealth;
use nalgebra::Vector3;
use protocol::{DeviceKind, DeviceStatus};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::watch;

pub const RDT_PORT: u16 = 49152;
pub const REQUEST_HEADER: u16 = 0x1234;
pub const CMD_STOP: u16 = 0x0000;
pub const CMD_STREAM: u16 = 0x0002;
pub const RECORD_LEN: usize = 36;
pub const NETFT_ID: &str = "reference-netft";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RdtRequest {
    pub command: u16,
    pub sample_count: u32,
}

impl RdtRequest {
    pub fn encode(&self) -> [u8; 8] {
        let mut b = [0u8; 8];
        b[0..2].copy_from_slice(&REQUEST_HEADER.to_be_bytes());
        b[2..4].copy_from_slice(&self.command.to_be_bytes());
        b[4..8].copy_from_slice(&self.sample_count.to_be_bytes());
        b
    }

    pub fn decode(b: &[u8]) -> Option<RdtRequest> {
        if b.len() != 8 || u16::from_be_bytes([b[0], b[1]]) != REQUEST_HEADER {
            return None;
        }
        Some(RdtRequest {
            command: u16::from_be_bytes([b[2], b[3]]),
            sample_count: u32::from_be_bytes([b[4], b[5], b[6], b[7]]),
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RdtRecord {
    pub rdt_sequence: u32,
    pub ft_sequence: u32,
    /// Non-zero: the sensor reports a problem (saturation, a broken gauge).
    pub status: u32,
    /// Fx Fy Fz Tx Ty Tz, counts.
    pub counts: [i32; 6],
}

impl RdtRecord {
    pub fn encode(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        b[0..4].copy_from_slice(&self.rdt_sequence.to_be_bytes());
        b[4..8].copy_from_slice(&self.ft_sequence.to_be_bytes());
        b[8..12].copy_from_slice(&self.status.to_be_bytes());
        for (k, c) in self.counts.iter().enumerate() {
            b[12 + 4 * k..16 + 4 * k].copy_from_slice(&c.to_be_bytes());
        }
        b
    }

    pub fn decode(b: &[u8]) -> Option<RdtRecord> {
        if b.len() != RECORD_LEN {
            return None;
        }
        let u = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        Some(RdtRecord {
            rdt_sequence: u(0),
            ft_sequence: u(4),
            status: u(8),
            counts: std::array::from_fn(|k| u(12 + 4 * k) as i32),
        })
    }
}

/// Counts per unit of the sensor's calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    pub counts_per_n: f64,
    pub counts_per_nm: f64,
}

impl Default for Calibration {
    fn default() -> Self {
        Calibration {
            counts_per_n: 1_000_000.0,
            counts_per_nm: 1_000_000.0,
        }
    }
}

/// One reading of the reference sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceReading {
    pub force_n: Vector3<f64>,
    pub torque_nmm: Vector3<f64>,
    pub received_at: Instant,
    pub status: u32,
}

impl Calibration {
    pub fn reading(&self, record: &RdtRecord, at: Instant) -> ForceReading {
        let c = record.counts.map(|v| v as f64);
        ForceReading {
            force_n: Vector3::new(c[0], c[1], c[2]) / self.counts_per_n,
            torque_nmm: Vector3::new(c[3], c[4], c[5]) / self.counts_per_nm * 1e3,
            received_at: at,
            status: record.status,
        }
    }

    pub fn counts(&self, force_n: &Vector3<f64>, torque_nmm: &Vector3<f64>) -> [i32; 6] {
        let f = force_n * self.counts_per_n;
        let t = torque_nmm * (self.counts_per_nm * 1e-3);
        [f.x, f.y, f.z, t.x, t.y, t.z]
            .map(|v| v.round().clamp(i32::MIN as f64, i32::MAX as f64) as i32)
    }
}

/// The Net F/T plugin: requests streaming, receives records, refuses
/// short, duplicate and out-of-order ones, flags a non-zero status, and
/// asks again (the sensor may have rebooted) when records stop for 250 ms.
pub struct NetFtPlugin {
    socket: UdpSocket,
    sensor: SocketAddr,
    calibration: Calibration,
    pub health: Arc<DeviceHealth>,
}

impl NetFtPlugin {
    pub async fn connect(
        sensor: SocketAddr,
        calibration: Calibration,
    ) -> std::io::Result<NetFtPlugin> {
        let bind: SocketAddr = if sensor.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        }
        .parse()
        .expect("address");
        let socket = UdpSocket::bind(bind).await?;
        Ok(NetFtPlugin {
            socket,
            sensor,
            calibration,
            health: DeviceHealth::new(
                NETFT_ID,
                DeviceKind::ForceSensor,
                &format!("reference force sensor, ATI Net F/T RDT at udp {sensor}"),
                Duration::from_millis(250),
            ),
        })
    }

    pub async fn run(self, out: watch::Sender<Option<ForceReading>>) {
        let start = RdtRequest {
            command: CMD_STREAM,
            sample_count: 0,
        }
        .encode();
        self.health.set_status(DeviceStatus::Connecting, "");
        let mut last: Option<u32> = None;
        let mut buffer = [0u8; 64];
        loop {
            if let Err(e) = self.socket.send_to(&start, self.sensor).await {
                self.health.set_status(
                    DeviceStatus::Disconnected,
                    format!("cannot send the RDT request: {e}"),
                );
            }
            loop {
                let received = tokio::time::timeout(
                    Duration::from_millis(250),
                    self.socket.recv_from(&mut buffer),
                )
                .await;
                let Ok(Ok((n, from))) = received else {
                    // Silent: ask again (a rebooted sensor forgets the request).
                    break;
                };
                if from.ip() != self.sensor.ip() {
                    continue;
                }
                let Some(record) = RdtRecord::decode(&buffer[..n]) else {
                    self.health
                        .record_error(format!("{n}-byte datagram is not an RDT record"));
                    continue;
                };
                if let Some(previous) = last {
                    let ahead = record.rdt_sequence.wrapping_sub(previous);
                    if ahead == 0 || ahead > u32::MAX / 2 {
                        self.health.record_error(format!(
                            "RDT record {} after {previous}: duplicate or out of order",
                            record.rdt_sequence
                        ));
                        continue;
                    }
                }
                last = Some(record.rdt_sequence);
                if record.status != 0 {
                    self.health
                        .record_error(format!("sensor status 0x{:08X}", record.status));
                }
                let now = Instant::now();
                out.send_replace(Some(self.calibration.reading(&record, now)));
                self.health.record_sample(now);
                if out.is_closed() {
                    let _ = self
                        .socket
                        .send_to(
                            &RdtRequest {
                                command: CMD_STOP,
                                sample_count: 0,
                            }
                            .encode(),
                            self.sensor,
                        )
                        .await;
                    return;
                }
            }
            // A sensor that comes back starts its sequence anew.
            last = None;
        }
    }
}
