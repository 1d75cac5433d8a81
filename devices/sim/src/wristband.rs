//! A simulated MiCarp wristband: two LSM6DS3 boards 25 mm from the forearm
//! axis, 120 deg apart about it, on a forearm tilted from horizontal, moved
//! by a prescribed wrist motion. Rigid-body kinematics give each board's
//! specific force (gravity and the board's own linear acceleration) and
//! angular rate; the LSM6DS3 datasheet gives the errors: accelerometer
//! noise 90 ug/sqrt(Hz) and gyro noise 7 mdps/sqrt(Hz) over a 75 Hz bandwidth
//! (150 Hz output), zero-g offsets of up to 40 mg and zero-rate levels of up
//! to 10 dps (drawn per board), and occasional all-zero samples.

use devices::input::ImuSample;
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Sample rate of the boards, Hz.
pub const RATE_HZ: f64 = 150.0;
const BANDWIDTH_HZ: f64 = 75.0;
const ACCEL_NOISE_G_PER_SQRT_HZ: f64 = 90e-6;
const GYRO_NOISE_DPS_PER_SQRT_HZ: f64 = 7e-3;
const BOARD_RADIUS_MM: f64 = 25.0;
const GRAVITY_MM_S2: f64 = 9806.65;

/// How the wristband is worn and read.
#[derive(Debug, Clone)]
pub struct Wristband {
    /// Forearm tilt below horizontal, deg (the roll is observable while the
    /// forearm is far from vertical).
    pub forearm_tilt_deg: f64,
    /// Relative roll of board 2 about the forearm axis, deg.
    pub board2_offset_deg: f64,
    pub with_gyros: bool,
    /// Fraction of samples that arrive as all zeros.
    pub false_zero_rate: f64,
    /// Pressure sensor voltage released / grasped, V.
    pub released_v: f64,
    pub grasped_v: f64,
}

impl Default for Wristband {
    fn default() -> Self {
        Wristband {
            forearm_tilt_deg: 10.0,
            board2_offset_deg: 120.0,
            with_gyros: true,
            false_zero_rate: 0.005,
            released_v: 3.0,
            grasped_v: 1.2,
        }
    }
}

/// The device's (board 1's) orientation in the world at t, given the
/// motion as (roll about the forearm rad, extra rotation of the whole
/// forearm); board 1's x axis is the forearm (catheter) axis.
pub type Motion<'a> = &'a dyn Fn(f64) -> (f64, Rotation3<f64>);

/// The true relative rotation taking board-2 vectors into board 1's frame.
pub fn board2_to_board1(band: &Wristband) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), band.board2_offset_deg.to_radians())
}

/// Samples at [`RATE_HZ`] over `duration_s`; `grasped(t)` says when the
/// hand holds the catheter.
pub fn simulate(
    band: &Wristband,
    motion: Motion,
    grasped: &dyn Fn(f64) -> bool,
    duration_s: f64,
    seed: u64,
) -> Vec<ImuSample> {
    let mut sim = WristbandSim::new(band, seed);
    let n = (duration_s * RATE_HZ) as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 / RATE_HZ;
            sim.sample(t, motion, grasped(t))
        })
        .collect()
}

/// The wristband sampled one instant at a time (for live simulation): its
/// offsets and biases are drawn once, from `seed`, as in [`simulate`].
pub struct WristbandSim {
    band: Wristband,
    rng: rand::rngs::StdRng,
    gauss: Normal<f64>,
    offsets: [Vector3<f64>; 2],
    biases: [Vector3<f64>; 2],
}

impl WristbandSim {
    pub fn new(band: &Wristband, seed: u64) -> WristbandSim {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let gauss = Normal::new(0.0, 1.0).expect("unit normal");
        let mut offset = || Vector3::from_fn(|_, _| rng.random_range(-0.04..0.04));
        let offsets = [offset(), offset()];
        let mut bias = || Vector3::from_fn(|_, _| rng.random_range(-10f64..10.0).to_radians());
        let biases = [bias(), bias()];
        WristbandSim {
            band: band.clone(),
            rng,
            gauss,
            offsets,
            biases,
        }
    }

    /// Both boards' readings at time `t_s` of the motion.
    pub fn sample(&mut self, t: f64, motion: Motion, grasped: bool) -> ImuSample {
        let band = &self.band;
        let accel_sigma = ACCEL_NOISE_G_PER_SQRT_HZ * BANDWIDTH_HZ.sqrt();
        let gyro_sigma = (GYRO_NOISE_DPS_PER_SQRT_HZ * BANDWIDTH_HZ.sqrt()).to_radians();
        let tilt =
            Rotation3::from_axis_angle(&Vector3::y_axis(), band.forearm_tilt_deg.to_radians());
        let r12 = board2_to_board1(band);
        let orientation = |t: f64| {
            let (roll, extra) = motion(t);
            extra * tilt * Rotation3::from_axis_angle(&Vector3::x_axis(), roll)
        };
        let board_offset = |k: usize| {
            let angle = if k == 0 {
                0.0
            } else {
                band.board2_offset_deg.to_radians()
            };
            Vector3::new(0.0, angle.cos(), angle.sin()) * BOARD_RADIUS_MM
        };
        let h = 1e-3;
        let position = |t: f64, k: usize| orientation(t) * board_offset(k);
        let rot = orientation(t);
        let angular = {
            let d: Matrix3<f64> =
                (orientation(t + h).matrix() - orientation(t - h).matrix()) / (2.0 * h);
            let w = rot.matrix().transpose() * d;
            Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)])
        };
        let specific_force = |k: usize| {
            let accel_mm_s2 =
                (position(t + h, k) - position(t, k) * 2.0 + position(t - h, k)) / (h * h);
            let world = accel_mm_s2 / GRAVITY_MM_S2 + Vector3::z();
            rot.inverse() * world
        };
        let (rng, gauss) = (&mut self.rng, &self.gauss);
        let mut noise3 = |sigma: f64| Vector3::from_fn(|_, _| sigma * gauss.sample(rng));
        let a1 = specific_force(0) + self.offsets[0] + noise3(accel_sigma);
        let a2 = r12.inverse() * specific_force(1) + self.offsets[1] + noise3(accel_sigma);
        let w1 = angular + self.biases[0] + noise3(gyro_sigma);
        let w2 = r12.inverse() * angular + self.biases[1] + noise3(gyro_sigma);
        let pressure = if grasped {
            band.grasped_v
        } else {
            band.released_v
        } + 0.02 * gauss.sample(rng);
        let zero = rng.random_bool(band.false_zero_rate);
        let arr = |v: Vector3<f64>| if zero { [0.0; 3] } else { [v.x, v.y, v.z] };
        ImuSample {
            t_s: t,
            a1_g: arr(a1),
            a2_g: arr(a2),
            w1_rad_s: band.with_gyros.then(|| arr(w1)),
            w2_rad_s: band.with_gyros.then(|| arr(w2)),
            pressure_v: pressure,
        }
    }
}

/// A smooth move of `amount` rad over `duration` s starting at `start`.
pub fn smooth_step(t: f64, start: f64, duration: f64, amount: f64) -> f64 {
    let x = ((t - start) / duration).clamp(0.0, 1.0);
    amount * (0.5 - 0.5 * (std::f64::consts::PI * x).cos())
}

/// A rotation of the whole forearm by small angles about the world axes.
pub fn wobble(t: f64, amplitude_deg: f64) -> Rotation3<f64> {
    let a = amplitude_deg.to_radians();
    Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::z()), a * (1.3 * t).sin())
        * Rotation3::from_axis_angle(
            &Unit::new_normalize(Vector3::y()),
            a * (0.9 * t + 1.0).sin(),
        )
}

/// A calibration recording: 2 s at rest, 16 s of free motion of the whole
/// wristband through its range, then 8 s of rolling the catheter.
pub fn calibration_recording(band: &Wristband, seed: u64) -> Vec<ImuSample> {
    let motion = |t: f64| {
        if t < 2.0 {
            (0.0, Rotation3::identity())
        } else if t < 18.0 {
            let u = t - 2.0;
            let free = Rotation3::from_axis_angle(
                &Unit::new_normalize(Vector3::new(0.3, 1.0, 0.2)),
                0.9 * (0.5 * u).sin(),
            ) * Rotation3::from_axis_angle(
                &Unit::new_normalize(Vector3::new(1.0, -0.2, 0.4)),
                1.2 * (0.31 * u).sin(),
            );
            (0.0, free)
        } else {
            ((t - 18.0).sin() * 1.5, Rotation3::identity())
        }
    };
    simulate(band, &motion, &|_| false, 26.0, seed)
}
