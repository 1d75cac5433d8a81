//! Synthetic loaded catheters from the forward rod: the ground truth of the
//! estimator tests, the benches and `cathsense bench estimators`. The loads
//! come from `rod`, never from an estimator, so no method is tested on itself.

use crate::rod::{
    solve_clamped, solve_with_normal_loads, NormalLoad, PointLoad, RodError, RodLoads,
    RodProperties, RodSolution,
};
use nalgebra::{Rotation3, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Per-axis RMS of the thesis's stereo calibration (Sec. 4.2.1), mm.
pub const STEREO_NOISE_MM: [f64; 3] = [0.21, 0.07, 0.35];

/// A catheter segment clamped at the origin with tangent +x under normal
/// contact loads, seen as points.
#[derive(Debug, Clone)]
pub struct LoadedCatheter {
    /// Evenly spaced in arc length from the port (first) to the tip.
    pub points_mm: Vec<[f64; 3]>,
    /// The loads as they act (normal to the deformed rod).
    pub loads: Vec<PointLoad>,
    pub length_mm: f64,
    pub rod: RodSolution,
}

impl LoadedCatheter {
    /// The force the port exerts on the catheter, N.
    pub fn base_force_n(&self) -> Vector3<f64> {
        -self.loads.iter().map(|l| l.force_n).sum::<Vector3<f64>>()
    }
}

/// One load: (arc length mm, magnitude N, angle of its initial normal
/// direction about the x axis, rad).
pub type LoadSpec = (f64, f64, f64);

/// Solves the segment under `spec` kept normal, samples `points` points and
/// adds Gaussian noise of `noise_mm` per axis (seeded).
pub fn loaded_catheter(
    length_mm: f64,
    ei_nmm2: f64,
    spec: &[LoadSpec],
    noise_mm: Option<[f64; 3]>,
    points: usize,
    seed: u64,
) -> Result<LoadedCatheter, RodError> {
    let props = RodProperties {
        length_mm,
        ei_nmm2,
        gj_nmm2: ei_nmm2 / 1.395,
    };
    let normal: Vec<NormalLoad> = spec
        .iter()
        .map(|&(s_mm, magnitude_n, phi)| NormalLoad {
            s_mm,
            magnitude_n,
            initial_direction: Vector3::new(0.0, phi.cos(), phi.sin()),
        })
        .collect();
    let (rod, loads) = solve_with_normal_loads(
        &props,
        Vector3::zeros(),
        Rotation3::identity(),
        &normal,
        &RodLoads::default(),
        400,
    )?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let points_mm = sample_points(&rod, length_mm, points, noise_mm, &mut rng);
    Ok(LoadedCatheter {
        points_mm,
        loads,
        length_mm,
        rod,
    })
}

/// `points` positions evenly spaced in arc length over the rod's first
/// `upto_mm`, mm.
pub(crate) fn positions_along(rod: &RodSolution, upto_mm: f64, points: usize) -> Vec<Vector3<f64>> {
    (0..points)
        .map(|j| rod.position_at(upto_mm * j as f64 / (points - 1) as f64))
        .collect()
}

/// [`positions_along`], each with Gaussian noise of `noise_mm` per axis
/// from `rng`.
fn sample_points(
    rod: &RodSolution,
    upto_mm: f64,
    points: usize,
    noise_mm: Option<[f64; 3]>,
    rng: &mut impl Rng,
) -> Vec<[f64; 3]> {
    let gauss = Normal::new(0.0, 1.0).expect("unit normal");
    positions_along(rod, upto_mm, points)
        .into_iter()
        .map(|p| {
            let n = noise_mm.map_or([0.0; 3], |s| [0, 1, 2].map(|k| s[k] * gauss.sample(rng)));
            [p.x + n[0], p.y + n[1], p.z + n[2]]
        })
        .collect()
}

/// Two frames of a catheter pushed along its own path against kinetic
/// friction (see [`pushed_catheter`]).
#[derive(Debug, Clone)]
pub struct PushedCatheter {
    /// The frame before, `advance_mm` less inserted (the same path).
    pub previous_points_mm: Vec<[f64; 3]>,
    pub current_points_mm: Vec<[f64; 3]>,
    /// Inserted length's change between the frames (the encoder's), mm.
    pub advance_mm: f64,
    /// The port's force on the catheter in the current frame, N.
    pub base_force_n: Vector3<f64>,
    /// The contacts' total friction on the catheter, N.
    pub friction_n: Vector3<f64>,
}

/// A catheter under the normal loads `spec` (as [`loaded_catheter`]) being
/// inserted: each contact also carries kinetic friction mu |f_n| against
/// the sliding, along -d1 (the loads dead at their solved values, solved
/// again with the friction). The frame before is the same curve
/// `advance_mm` shorter: the material slid along a fixed path. Each frame
/// is `points` points with independent Gaussian noise `noise_mm` per axis
/// (seeded).
#[allow(clippy::too_many_arguments)]
pub fn pushed_catheter(
    length_mm: f64,
    ei_nmm2: f64,
    spec: &[LoadSpec],
    mu: f64,
    advance_mm: f64,
    noise_mm: Option<[f64; 3]>,
    points: usize,
    seed: u64,
) -> Result<PushedCatheter, RodError> {
    let normal = loaded_catheter(length_mm, ei_nmm2, spec, None, points, seed)?;
    let props = RodProperties {
        length_mm,
        ei_nmm2,
        gj_nmm2: ei_nmm2 / 1.395,
    };
    let mut loads = RodLoads::default();
    let mut friction_n = Vector3::zeros();
    for l in &normal.loads {
        let k = normal
            .rod
            .s_mm
            .partition_point(|x| *x < l.s_mm)
            .min(normal.rod.s_mm.len() - 1);
        let d1 = normal.rod.rotation[k] * Vector3::x();
        let f = -d1 * (mu * l.force_n.norm());
        friction_n += f;
        loads.points.push(*l);
        loads.points.push(PointLoad {
            s_mm: l.s_mm,
            force_n: f,
        });
    }
    let rod = solve_clamped(&props, Vector3::zeros(), Rotation3::identity(), &loads, 600)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let current_points_mm = sample_points(&rod, length_mm, points, noise_mm, &mut rng);
    let previous_points_mm =
        sample_points(&rod, length_mm - advance_mm, points, noise_mm, &mut rng);
    Ok(PushedCatheter {
        previous_points_mm,
        current_points_mm,
        advance_mm,
        base_force_n: rod.base_force_n(),
        friction_n,
    })
}

/// `count` load sets from `seed` for a `length_mm` segment, cycling through
/// one, two and three contacts ([`random_spec`]'s loads): the cases of the
/// estimator tests and `bench estimators`.
pub fn random_specs(seed: u64, count: usize, length_mm: f64) -> Vec<Vec<LoadSpec>> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..count)
        .map(|k| random_spec(&mut rng, length_mm, 1 + k % 3))
        .collect()
}

/// `contacts` loads of 0.05-0.5 N at least 15 % of the length
/// apart in the distal 70 % (the tip in half the cases), random directions.
fn random_spec(rng: &mut impl Rng, length_mm: f64, contacts: usize) -> Vec<LoadSpec> {
    let mut spec: Vec<LoadSpec> = Vec::new();
    while spec.len() < contacts {
        let s = if spec.is_empty() && rng.random_bool(0.5) {
            length_mm
        } else {
            rng.random_range(0.3 * length_mm..length_mm)
        };
        if spec
            .iter()
            .all(|(t, _, _)| (t - s).abs() >= 0.15 * length_mm)
        {
            spec.push((
                s,
                rng.random_range(0.05..0.5),
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            ));
        }
    }
    spec
}

/// Table 5.1's steerable section: 40 mm of EI `ei_nmm2`, bent by a tendon
/// moment of -18 N*mm about z, then pushed by a tip force of `force_n`
/// normal to its deformed tip, opening the bend. Returns the rod and the
/// true tip force.
pub fn steerable_section(
    ei_nmm2: f64,
    force_n: f64,
) -> Result<(RodSolution, Vector3<f64>), RodError> {
    let props = RodProperties {
        length_mm: 40.0,
        ei_nmm2,
        gj_nmm2: ei_nmm2 / 1.49,
    };
    let moment = RodLoads {
        tip_moment_nmm: Vector3::new(0.0, 0.0, -18.0),
        ..RodLoads::default()
    };
    let bent = solve_clamped(
        &props,
        Vector3::zeros(),
        Rotation3::identity(),
        &moment,
        400,
    )?;
    let tip = [NormalLoad {
        s_mm: 40.0,
        magnitude_n: force_n,
        initial_direction: bent.opening_normal_at_tip(),
    }];
    let (rod, acting) = solve_with_normal_loads(
        &props,
        Vector3::zeros(),
        Rotation3::identity(),
        &tip,
        &moment,
        400,
    )?;
    Ok((rod, acting[0].force_n))
}

/// `points` points of a catheter at rest, unloaded: straight along x for
/// `straight_mm` from the origin, then its pre-curved tip, a circular arc
/// of `curve`, bending in the plane that holds x and the direction
/// `plane_deg` about x from +y.
pub fn pre_curved_at_rest(
    straight_mm: f64,
    curve: crate::catheter::TipCurve,
    plane_deg: f64,
    points: usize,
) -> Vec<[f64; 3]> {
    let kappa = curve.curvature_per_mm();
    let normal = Vector3::new(
        0.0,
        plane_deg.to_radians().cos(),
        plane_deg.to_radians().sin(),
    );
    let length_mm = straight_mm + curve.length_mm;
    (0..points)
        .map(|j| {
            let s = length_mm * j as f64 / (points - 1) as f64;
            let p = if s <= straight_mm {
                Vector3::x() * s
            } else {
                let phi = kappa * (s - straight_mm);
                Vector3::x() * (straight_mm + phi.sin() / kappa)
                    + normal * ((1.0 - phi.cos()) / kappa)
            };
            [p.x, p.y, p.z]
        })
        .collect()
}

/// `text` with one character replaced, inserted or removed (at `at` modulo
/// its length; `how` modulo 3 picks which): a single corruption of a valid
/// message, for the fuzz tests of every parser.
pub fn corrupted_text(text: &str, at: usize, with: char, how: u8) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    let at = at % (chars.len() + 1);
    match how % 3 {
        0 if at < chars.len() => chars[at] = with,
        1 => chars.insert(at, with),
        _ if at < chars.len() => {
            chars.remove(at);
        }
        _ => chars.push(with),
    }
    chars.into_iter().collect()
}

/// `points` (`spacing_mm` apart) with AR(1) noise along the curve:
/// correlation length `corr_mm`, per-axis stationary RMS [`STEREO_NOISE_MM`].
/// It looks like shape (a segmentation that wanders along the edge), so no
/// fit averages it away.
pub fn correlated_noise(
    points: &[[f64; 3]],
    spacing_mm: f64,
    corr_mm: f64,
    seed: u64,
) -> Vec<[f64; 3]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let gauss = Normal::new(0.0, 1.0).unwrap();
    let rho = (-spacing_mm / corr_mm).exp();
    let innovation = (1.0 - rho * rho).sqrt();
    let mut state = [0, 1, 2].map(|k| STEREO_NOISE_MM[k] * gauss.sample(&mut rng));
    points
        .iter()
        .map(|p| {
            for k in 0..3 {
                state[k] =
                    rho * state[k] + innovation * STEREO_NOISE_MM[k] * gauss.sample(&mut rng);
            }
            [p[0] + state[0], p[1] + state[1], p[2] + state[2]]
        })
        .collect()
}
