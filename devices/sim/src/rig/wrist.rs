//! The simulated surgeon's wrist on the MiCarp wristband: while the rig's
//! operator turns the catheter, the surgeon's wrist turns with it (grasped)
//! and re-grasps beyond a comfortable range, as one does to rotate a
//! catheter by more than a wrist allows; the wristband's two IMUs (LSM6DS3
//! model, noise and false zero samples, `micarp::simulation`) are sent as
//! the firmware's UDP datagrams (`micarp::wire`) to the real MiCarp plugin.

use crate::wristband::{self, Wristband, WristbandSim, RATE_HZ};
use devices::micarp::wire::encode_pair;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A catheter rotation the surgeon's hand follows, deg (f64 bits), shared
/// by the rig (writer) and the wrist (reader).
#[derive(Debug, Clone, Default)]
pub struct SharedRotation(Arc<AtomicU64>);

impl SharedRotation {
    pub fn set_deg(&self, deg: f64) {
        self.0.store(deg.to_bits(), Ordering::Relaxed);
    }

    pub fn deg(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// Widest wrist roll either way from where the grasp began, deg.
pub const WRIST_RANGE_DEG: f64 = 80.0;
/// Fastest wrist roll, deg/s.
const WRIST_RATE_DEG_S: f64 = 120.0;
/// Time the hand is off the catheter to re-grasp, s.
const REGRASP_S: f64 = 0.4;

/// The surgeon's hand: the wrist roll that follows the catheter rotation,
/// with re-grasps.
#[derive(Debug, Clone)]
pub struct Hand {
    /// Wrist roll, deg.
    pub wrist_deg: f64,
    /// Catheter rotation when the current grasp began, deg.
    grasp_start_catheter_deg: f64,
    wrist_at_grasp_deg: f64,
    /// Re-grasping until this time, s.
    released_until: Option<f64>,
}

impl Hand {
    pub fn new(catheter_deg: f64) -> Hand {
        Hand {
            wrist_deg: 0.0,
            grasp_start_catheter_deg: catheter_deg,
            wrist_at_grasp_deg: 0.0,
            released_until: None,
        }
    }

    /// Advances to `t_s` following `catheter_deg`; returns whether grasped.
    pub fn step(&mut self, t_s: f64, dt_s: f64, catheter_deg: f64) -> bool {
        let max = WRIST_RATE_DEG_S * dt_s;
        if let Some(until) = self.released_until {
            // Hand off the catheter: the wrist returns towards neutral.
            self.wrist_deg -= self.wrist_deg.clamp(-max, max);
            if t_s < until {
                return false;
            }
            // Re-grasped: the hand catches up what the catheter turned
            // meanwhile, from where the last grasp ended.
            self.released_until = None;
            self.wrist_at_grasp_deg = self.wrist_deg;
        }
        let wanted = self.wrist_at_grasp_deg + (catheter_deg - self.grasp_start_catheter_deg);
        if wanted.abs() > WRIST_RANGE_DEG {
            // The catheter must turn further than the wrist goes: re-grasp.
            self.released_until = Some(t_s + REGRASP_S);
            self.grasp_start_catheter_deg += self.wrist_deg - self.wrist_at_grasp_deg;
            return false;
        }
        self.wrist_deg += (wanted - self.wrist_deg).clamp(-max, max);
        true
    }
}

/// Sends the wristband's datagrams to `target` at the boards' 150 Hz until
/// `stop` is set, the wrist following `rotation`.
pub fn run_wristband(
    target: SocketAddr,
    rotation: SharedRotation,
    seed: u64,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::io::Result<()> {
    let socket = UdpSocket::bind("127.0.0.1:0")?;
    let band = Wristband::default();
    let mut sim = WristbandSim::new(&band, seed);
    let mut hand = Hand::new(rotation.deg());
    let dt = 1.0 / RATE_HZ;
    let start = Instant::now();
    let mut history: [(f64, f64); 3] = [(0.0, 0.0); 3];
    for k in 0u32.. {
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        let t = k as f64 * dt;
        let grasped = hand.step(t, dt, rotation.deg());
        // The roll as a smooth function of time around `t` for the IMU model
        // (it differentiates the motion): quadratic through the last samples.
        history = [history[1], history[2], (t, hand.wrist_deg.to_radians())];
        let [(t0, r0), (t1, r1), (t2, r2)] = history;
        let roll = move |x: f64| {
            if k < 2 {
                return r2;
            }
            let l0 = (x - t1) * (x - t2) / ((t0 - t1) * (t0 - t2));
            let l1 = (x - t0) * (x - t2) / ((t1 - t0) * (t1 - t2));
            let l2 = (x - t0) * (x - t1) / ((t2 - t0) * (t2 - t1));
            r0 * l0 + r1 * l1 + r2 * l2
        };
        let motion = move |x: f64| (roll(x), wristband::wobble(x, 3.0));
        let sample = sim.sample(t, &motion, grasped);
        for datagram in encode_pair(&sample, k, 1500) {
            // A full kernel buffer drops a datagram, as a real link would.
            let _ = socket.send_to(&datagram, target);
        }
        let due = start + Duration::from_secs_f64(t + dt);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hand_follows_the_catheter_and_regrasps_beyond_its_range() {
        let mut hand = Hand::new(0.0);
        let dt = 1.0 / RATE_HZ;
        let mut grasped_turn = 0.0;
        let mut last_wrist = 0.0;
        let mut regrasps = 0;
        let mut was_grasped = true;
        // The catheter turns 300 deg over 6 s.
        for k in 0..(8.0 * RATE_HZ) as usize {
            let t = k as f64 * dt;
            let catheter = 300.0 * (t / 6.0).min(1.0);
            let grasped = hand.step(t, dt, catheter);
            assert!(hand.wrist_deg.abs() <= WRIST_RANGE_DEG + 1e-9);
            if grasped && was_grasped {
                grasped_turn += hand.wrist_deg - last_wrist;
            }
            if grasped && !was_grasped {
                regrasps += 1;
            }
            was_grasped = grasped;
            last_wrist = hand.wrist_deg;
        }
        assert!(regrasps >= 3, "{regrasps} re-grasps");
        // What the wrist turned while grasped adds up to the catheter's turn.
        assert!((grasped_turn - 300.0).abs() < 10.0, "{grasped_turn}");
    }
}
