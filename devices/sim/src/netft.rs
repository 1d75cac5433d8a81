//! A simulated ATI Net F/T: answers the Raw Data Transfer requests of
//! [`devices::reference::netft`] on a UDP socket with a streamed reading.

use devices::reference::netft::{Calibration, RdtRecord, RdtRequest, CMD_STOP, CMD_STREAM};
use nalgebra::Vector3;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

/// A simulated Net F/T: answers RDT requests on `socket` by streaming
/// `reading()` (force N, torque N*mm) at `rate_hz` until a stop request.
pub async fn simulate_netft(
    socket: UdpSocket,
    calibration: Calibration,
    rate_hz: f64,
    reading: impl Fn(f64) -> (Vector3<f64>, Vector3<f64>),
) -> std::io::Result<()> {
    let mut buffer = [0u8; 64];
    let (mut client, mut remaining): (Option<SocketAddr>, Option<u32>) = (None, None);
    let start = Instant::now();
    let mut sequence = 0u32;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
    loop {
        tokio::select! {
            got = socket.recv_from(&mut buffer) => {
                let (n, from) = got?;
                match RdtRequest::decode(&buffer[..n]) {
                    Some(RdtRequest { command: CMD_STREAM, sample_count }) => {
                        client = Some(from);
                        remaining = (sample_count > 0).then_some(sample_count);
                    }
                    Some(RdtRequest { command: CMD_STOP, .. }) => client = None,
                    _ => {}
                }
            }
            _ = tick.tick() => {
                let Some(to) = client else { continue };
                let t = start.elapsed().as_secs_f64();
                let (force, torque) = reading(t);
                sequence = sequence.wrapping_add(1);
                let record = RdtRecord {
                    rdt_sequence: sequence,
                    ft_sequence: (t * 7000.0) as u32,
                    status: 0,
                    counts: calibration.counts(&force, &torque),
                };
                socket.send_to(&record.encode(), to).await?;
                if let Some(r) = remaining.as_mut() {
                    *r -= 1;
                    if *r == 0 {
                        client = None;
                    }
                }
            }
        }
    }
}
