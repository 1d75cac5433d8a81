//! A synthetic stereo bench: two 1080p cameras about 60 deg apart, 450-550 mm
//! from a 160 mm catheter, and checkerboard poses that both cameras see.
//! Ground truth for the tests, the benches and the CLI's end-to-end tests
//! (the simulated rig builds its own scene on the same pieces).

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use vision::calibrate::BoardSpec;
use vision::camera::PinholeCamera;
use vision::triangulate::PixelPair;

/// Centre of the observed volume, world frame, mm.
pub const TARGET_MM: [f64; 3] = [75.0, 5.0, 8.0];

/// The two cameras (left from the front, right from above-front).
pub fn cameras() -> (PinholeCamera, PinholeCamera) {
    let target = Vector3::from(TARGET_MM);
    let left = PinholeCamera::look_at(
        Vector3::new(40.0, -520.0, 140.0),
        target,
        Vector3::z(),
        1920,
        1080,
        32.0,
    );
    let right = PinholeCamera::look_at(
        Vector3::new(150.0, -260.0, 460.0),
        target,
        Vector3::z(),
        1920,
        1080,
        32.0,
    );
    (left, right)
}

/// `n` samples of a 3D catheter from the port at the origin, about 160 mm,
/// bending in y and z.
pub fn catheter_curve(n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|i| {
            let t = 150.0 * i as f64 / (n - 1) as f64;
            Vector3::new(t, 20.0 * (t / 40.0).sin(), 15.0 * (1.0 - (t / 50.0).cos()))
        })
        .collect()
}

/// The calibration board used with this bench: 9 x 6 inner corners, 10 mm.
pub const BOARD: BoardSpec = BoardSpec {
    inner_corners: [9, 6],
    square_mm: 10.0,
};

/// Pose `k` of a deterministic sequence of board poses facing both cameras
/// (tilted up to about 20 deg, shifted up to 25 mm): (orientation, origin of
/// the first inner corner), world frame.
pub fn board_pose(k: usize) -> (Rotation3<f64>, Vector3<f64>) {
    let n = Vector3::new(0.0, -0.7, 0.55).normalize();
    let x_b = Vector3::x();
    let y_b = n.cross(&x_b);
    let base = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_b, y_b, n]));
    let a = k as f64;
    let tilt = Rotation3::from_axis_angle(&Unit::new_normalize(x_b), 0.35 * (1.3 * a).sin())
        * Rotation3::from_axis_angle(&Unit::new_normalize(y_b), 0.4 * (0.9 * a + 0.5).cos());
    let orientation = tilt * base;
    let shift = Vector3::new(
        25.0 * (0.7 * a).sin(),
        10.0 * (1.1 * a).cos(),
        15.0 * (0.5 * a).sin(),
    );
    let half = Vector3::new(4.0 * BOARD.square_mm, 2.5 * BOARD.square_mm, 0.0);
    (
        orientation,
        Vector3::from(TARGET_MM) + shift - orientation * half,
    )
}

/// Pixel pairs and world points of a 8 x 6 x 5 grid filling the observed
/// volume (175 x 60 x 40 mm around the catheter): the correspondences a
/// calibration of the linear Psi would use.
pub fn volume_correspondences(
    left: &PinholeCamera,
    right: &PinholeCamera,
) -> (Vec<PixelPair>, Vec<Vector3<f64>>) {
    let mut pairs = Vec::new();
    let mut world = Vec::new();
    for i in 0..8 {
        for j in 0..6 {
            for k in 0..5 {
                let p = Vector3::new(
                    -10.0 + 25.0 * i as f64,
                    -30.0 + 12.0 * j as f64,
                    -10.0 + 10.0 * k as f64,
                );
                if let (Some((l, _)), Some((r, _))) = (left.project(&p), right.project(&p)) {
                    pairs.push(([l.x, l.y], [r.x, r.y]));
                    world.push(p);
                }
            }
        }
    }
    (pairs, world)
}
