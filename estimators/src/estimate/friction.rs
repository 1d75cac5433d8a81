//! Friction from the material velocity (docs/thesis.md). The thesis's Eq. 69
//! takes the sliding direction from c_dot at a fixed curve parameter, which
//! misses axial sliding entirely (a catheter pushed along a fixed path does
//! not change shape at fixed s). The material point at arc length sigma
//! from the port, sigma0 + L(t) - L(t0) for an inextensible catheter
//! inserted by L(t), moves at
//!   v(sigma) = L' d1 + dc/dt|sigma,
//! the insertion rate along the rod plus the shape's change at that arc
//! length. The change's tangential part follows from its transverse part
//! (d1 . dc/dt vanishes at a fixed port and d/dsigma (d1 . dc/dt) =
//! d1' . dc/dt, since |d1| = 1), so it is integrated from the port rather
//! than read off two fits whose ends and arc lengths carry the stereo
//! noise (a few tenths of a mm at 30 frames/s is several mm/s along the
//! rod: as much as the insertion itself). L' is the encoder's advance
//! between the frames when they carry the inserted length, else the
//! fitted lengths' difference.
//!
//! A contact with normal force f_n then carries the kinetic friction
//! -mu |f_n| sgn(v . d1) d1 on the catheter (Coulomb, along the rod:
//! transverse sliding at a wall contact is the normal direction's
//! business). Where the sliding speed is below [`STATIC_SPEED_MM_S`] the
//! contact is taken as sticking and its friction left out (static friction
//! is indeterminate from one frame).
//!
//! After the insertion reverses, the contacts do not all slide the new way
//! at once: the catheter's slack along its path (the axial compression a
//! push stored against the walls) is taken up first, and until then the
//! friction still acts the old way at the contacts it has not reached.
//! [`DahlState`] carries this as Dahl's friction model (first order in the
//! displacement): the developed friction relaxes toward the new direction
//! over the encoder's travel: after a push, over the slack the push stored
//! (the kinetic friction over [`SLACK_STIFFNESS_N_PER_MM`]); after a pull,
//! over [`TAKE_UP_MM`].

use super::moment_balance::Balance;
use crate::shape::Shape;
use nalgebra::{DVector, Vector3};

/// Sliding speed below which a contact is taken as sticking, mm/s.
pub const STATIC_SPEED_MM_S: f64 = 0.5;

/// The stiffness of a pushed catheter's slack along its path, N/mm: a
/// pushed catheter stores slack against the walls (compressed, bowed into
/// them) in proportion to the friction it pushed against, and a
/// retraction takes it up before the distal contacts slide back. Dahl's
/// length is the kinetic friction over this; fitted on the simulated rig's
/// jammed bca run at seed 14 (20 mm after a push against about 2 N).
pub const SLACK_STIFFNESS_N_PER_MM: f64 = 0.1;

/// The insertion over which the friction turns after a pull, mm: a pulled
/// catheter is taut along the inside of its curves, so a push loads the
/// contacts at once.
pub const TAKE_UP_MM: f64 = 0.5;

/// Dahl's friction state from the encoder's travel: the direction the
/// contacts' friction has developed in, from -1 (fully retracting) to +1
/// (fully inserting).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DahlState {
    developed: Option<f64>,
}

impl DahlState {
    /// Before any travel: the first motion's friction is taken as developed.
    pub fn new() -> DahlState {
        DahlState { developed: None }
    }

    /// After `advance_mm` of travel (positive inserting) against the
    /// contacts' kinetic friction `kinetic_n` (mu sum |f_n|, N, which sets
    /// the slack a push stored): the state relaxes toward the travel's
    /// direction, dz/dx = (sgn(dx) - z) / length (the release after a push,
    /// the take-up after a pull), integrated exactly over the step. Returns
    /// how much it turned (the change of the state, 0 to 2).
    pub fn advance(&mut self, advance_mm: f64, kinetic_n: f64) -> f64 {
        if !advance_mm.is_finite() || advance_mm == 0.0 {
            return 0.0;
        }
        let direction = advance_mm.signum();
        let z = self.developed.unwrap_or(direction);
        let length_mm = if direction < 0.0 {
            (kinetic_n / SLACK_STIFFNESS_N_PER_MM).max(TAKE_UP_MM)
        } else {
            TAKE_UP_MM
        };
        let next = direction + (z - direction) * (-advance_mm.abs() / length_mm).exp();
        self.developed = Some(next);
        (next - z).abs()
    }

    /// The developed direction, from -1 (retracting) to +1 (inserting);
    /// None before any travel.
    pub fn developed(&self) -> Option<f64> {
        self.developed
    }
}

/// Kinetic friction with the material velocity of the frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Friction {
    /// Kinetic friction coefficient.
    pub mu: f64,
    /// Material velocity at s = k / (n - 1) of the current frame, mm/s.
    velocity_mm_s: Vec<Vector3<f64>>,
    /// The encoder's direction of travel (+1 inserting, -1 retracting)
    /// and the friction developed along +1 ([`DahlState`]), when known.
    dahl: Option<(f64, f64)>,
}

impl Friction {
    /// From the previous and the current frame's fitted shapes, `dt_s`
    /// apart; `advance_mm`: the inserted length's change between them
    /// (the robot's encoder), when known.
    pub fn from_frames(
        mu: f64,
        previous: &Shape,
        current: &Shape,
        dt_s: f64,
        advance_mm: Option<f64>,
    ) -> Option<Friction> {
        if !(dt_s > 0.0 && dt_s.is_finite() && mu >= 0.0) {
            return None;
        }
        let (l_now, l_prev) = (current.length_mm(), previous.length_mm());
        let insertion_mm_s = advance_mm
            .filter(|a| a.is_finite())
            .unwrap_or(l_now - l_prev)
            / dt_s;
        let tip = previous.sample(1.0);
        let n = 101;
        let h_mm = l_now / (n - 1) as f64;
        let samples: Vec<_> = (0..n)
            .map(|k| current.sample(k as f64 / (n - 1) as f64))
            .collect();
        // The shape's change at fixed arc length from the port, transverse
        // to the rod (beyond the previous frame's tip: its tip tangent).
        let transverse: Vec<Vector3<f64>> = samples
            .iter()
            .map(|x| {
                let sigma = x.s * l_now;
                let before = if sigma <= l_prev {
                    previous.position_mm(sigma / l_prev)
                } else {
                    tip.position_mm + tip.frame.d1 * (sigma - l_prev)
                };
                let change = (x.position_mm - before) / dt_s;
                change - x.frame.d1 * change.dot(&x.frame.d1)
            })
            .collect();
        // Its tangential part: the integral of d1' . (dc/dt) from the port.
        let mut along = vec![0.0; n];
        for k in 1..n {
            let d1_rate = (samples[k].frame.d1 - samples[k - 1].frame.d1) / h_mm;
            let mean = (transverse[k] + transverse[k - 1]) * 0.5;
            along[k] = along[k - 1] + d1_rate.dot(&mean) * h_mm;
        }
        let velocity_mm_s = samples
            .iter()
            .zip(&transverse)
            .zip(&along)
            .map(|((x, t), a)| x.frame.d1 * (insertion_mm_s + a) + t)
            .collect();
        Some(Friction {
            mu,
            velocity_mm_s,
            dahl: None,
        })
    }

    /// The same with the friction developed as `state` says after the
    /// encoder's `advance_mm`: where a contact slides the way the encoder
    /// moves, its friction is the state's share of the kinetic (the old
    /// way until the slack is taken up); where it slides against it (the
    /// shape's own change), the kinetic against its sliding.
    pub fn with_dahl(mut self, state: &DahlState, advance_mm: f64) -> Friction {
        self.dahl = state
            .developed()
            .filter(|_| advance_mm.is_finite() && advance_mm != 0.0)
            .map(|z| (advance_mm.signum(), z.clamp(-1.0, 1.0)));
        self
    }

    /// Material velocity at s, mm/s (linear between the samples).
    pub fn velocity_mm_s(&self, s: f64) -> Vector3<f64> {
        let n = self.velocity_mm_s.len();
        let x = (s.clamp(0.0, 1.0) * (n - 1) as f64).min((n - 1) as f64 - 1e-12);
        let i = x.floor() as usize;
        let t = x - i as f64;
        self.velocity_mm_s[i] * (1.0 - t) + self.velocity_mm_s[i + 1] * t
    }

    /// The friction on the catheter at a contact of normal force `normal_n`
    /// at s with tangent `d1`, N.
    pub fn force_n(&self, s: f64, d1: &Vector3<f64>, normal_n: &Vector3<f64>) -> Vector3<f64> {
        -d1 * (self.signed_mu(s, d1) * normal_n.norm())
    }

    /// The friction coefficient with the sign of the sliding along `d1` at
    /// s (0 where the contact sticks): the friction there is
    /// -signed_mu |f_n| d1.
    pub fn signed_mu(&self, s: f64, d1: &Vector3<f64>) -> f64 {
        let sliding = self.velocity_mm_s(s).dot(d1);
        if sliding.abs() < STATIC_SPEED_MM_S {
            0.0
        } else {
            match self.dahl {
                Some((direction, z)) if sliding.signum() == direction => self.mu * z,
                _ => self.mu * sliding.signum(),
            }
        }
    }
}

/// A contact's point of application for friction: its locus, position and
/// tangent, the normal-plane axes its two coefficients act along, and its
/// friction coefficient signed by the sliding (0 where it sticks or without
/// friction): with the normal force f_n it carries -signed_mu |f_n| tangent.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrictionPoint {
    pub s: f64,
    pub position: Vector3<f64>,
    pub tangent: Vector3<f64>,
    pub normal_axes: [Vector3<f64>; 2],
    pub signed_mu: f64,
}

impl FrictionPoint {
    /// At s of the fitted shape, with the friction model's sliding there.
    pub fn at(shape: &Shape, s: f64, friction: Option<&Friction>) -> FrictionPoint {
        let x = shape.sample(s);
        FrictionPoint {
            s,
            position: x.position_mm,
            tangent: x.frame.d1,
            normal_axes: [x.frame.d2, x.frame.d3],
            signed_mu: friction.map_or(0.0, |f| f.signed_mu(s, &x.frame.d1)),
        }
    }

    /// Its friction with the normal coefficients (a, b), N.
    pub fn friction_n(&self, a: f64, b: f64) -> Vector3<f64> {
        -self.tangent
            * (self.signed_mu * (self.normal_axes[0] * a + self.normal_axes[1] * b).norm())
    }

    /// Its total force with the normal coefficients (a, b), N.
    pub fn force_n(&self, a: f64, b: f64) -> Vector3<f64> {
        self.normal_axes[0] * a + self.normal_axes[1] * b + self.friction_n(a, b)
    }
}

/// Passes of [`iterate`] before it gives up on a frame.
const MAX_PASSES: usize = 30;

/// The change in every contact's friction (N) below which [`iterate`] has
/// settled: a tenth of a millinewton.
const SETTLED_N: f64 = 1e-4;

/// Kinetic friction iterated with the normal forces it depends on: its
/// moments enter the balance, so re-solve the normal coefficients with the
/// measured moments less the friction's, fixed-point passes until every
/// contact's friction changes by less than [`SETTLED_N`]. `friction_of`
/// maps the normal coefficients to the contacts' friction forces and their
/// moments in the balance's rows (2 J); `solve` maps measured moments
/// (2 J) to (coefficients, RSS). Returns the solution and the friction
/// forces, or the frictionless solution with zero friction when the
/// iteration does not settle in [`MAX_PASSES`] or feeds the friction back
/// into ever larger normal forces (an ill-conditioned frame).
///
/// The passes contract by the friction's share of the bending: on the
/// simulated rig's long insertions (mu 0.28, four contacts along a curved
/// catheter) by about 4 per pass, where eight passes to 1e-6 N had left
/// 13 % of its frames frictionless.
pub(crate) fn iterate(
    measured: &DVector<f64>,
    frictionless: (DVector<f64>, f64),
    friction_of: impl Fn(&DVector<f64>) -> (Vec<Vector3<f64>>, DVector<f64>),
    solve: impl Fn(&DVector<f64>) -> Option<(DVector<f64>, f64)>,
) -> ((DVector<f64>, f64), Vec<Vector3<f64>>) {
    let contacts = frictionless.0.len() / 2;
    let mut friction = vec![Vector3::zeros(); contacts];
    let mut current = frictionless.clone();
    for _ in 0..MAX_PASSES {
        let (next, moments) = friction_of(&current.0);
        let change = next
            .iter()
            .zip(&friction)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        friction = next;
        if let Some(solved) = solve(&(measured - moments)) {
            current = solved;
        }
        if change < SETTLED_N {
            let total = |x: &DVector<f64>| x.norm();
            if total(&current.0) < 3.0 * total(&frictionless.0) + 0.1 {
                return (current, friction);
            }
            break;
        }
    }
    (frictionless, vec![Vector3::zeros(); contacts])
}

/// [`iterate`]'s `friction_of` for point contacts: each contact's friction
/// from its normal force, and their moments about the balance's stations.
pub(crate) fn point_contacts<'a>(
    balance: &'a Balance,
    points: &'a [FrictionPoint],
) -> impl Fn(&DVector<f64>) -> (Vec<Vector3<f64>>, DVector<f64>) + 'a {
    move |x| {
        let mut moments = DVector::zeros(balance.rows());
        let forces = points
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let f = p.friction_n(x[2 * k], x[2 * k + 1]);
                moments += balance.point_force_moments(p.s, &p.position, &f);
                f
            })
            .collect();
        (forces, moments)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::balance::{self, BalanceOptions};
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::{loaded_catheter, pushed_catheter, STEREO_NOISE_MM};

    const EI: f64 = 715.7;

    /// A fixed point that contracts by 4 per pass (one contact whose
    /// friction, a quarter of its normal force, takes that much off the
    /// measured moment) settles: eight passes to 1e-6 N had returned it
    /// frictionless, as on 13 % of the rig's long-insertion frames.
    #[test]
    fn a_slowly_contracting_friction_iteration_settles() {
        let measured = DVector::from_vec(vec![1.0, 0.5]);
        // The normal coefficients are the measured moments less the
        // friction's; the friction is 0.25 |f_n| along x, its moment
        // 0.25 |f_n| in the first row.
        let solve = |m: &DVector<f64>| Some((m.clone(), 0.0));
        let friction_of = |x: &DVector<f64>| {
            let f = 0.25 * x.norm();
            (
                vec![Vector3::new(f, 0.0, 0.0)],
                DVector::from_vec(vec![f, 0.0]),
            )
        };
        let frictionless = (measured.clone(), 0.0);
        let ((x, _), friction) = iterate(&measured, frictionless, friction_of, solve);
        assert!(friction[0].x > 0.2, "friction {friction:?}");
        // The fixed point: x = measured - (0.25 |x|, 0).
        let residual = (&measured - DVector::from_vec(vec![0.25 * x.norm(), 0.0]) - &x).norm();
        assert!(residual < 1e-4, "{x} off the fixed point by {residual}");
    }

    /// A catheter pushed 1 mm along its own path in 50 ms with wall contacts
    /// `spec` carrying kinetic friction mu |f_n| against the motion
    /// (`synthetic::pushed_catheter`), fitted, with the encoder's advance.
    /// Returns (current shape, friction model, true port force, true total
    /// friction).
    fn pushed(
        spec: &[crate::synthetic::LoadSpec],
        mu: f64,
        noise_seed: Option<u64>,
    ) -> (Shape, Friction, Vector3<f64>, Vector3<f64>) {
        let (length, step_mm, dt) = (60.0, 1.0, 0.05);
        let noise = noise_seed.map(|_| STEREO_NOISE_MM);
        let case = pushed_catheter(
            length,
            EI,
            spec,
            mu,
            step_mm,
            noise,
            400,
            noise_seed.unwrap_or(0),
        )
        .unwrap();
        let current = fit(&case.current_points_mm, &FitOptions::default()).unwrap();
        let previous = fit(&case.previous_points_mm, &FitOptions::default()).unwrap();
        let model = Friction::from_frames(mu, &previous, &current, dt, Some(step_mm)).unwrap();
        // The material slides along the rod at the insertion rate.
        let rate = step_mm / dt;
        for s in [0.3, 0.6, 1.0] {
            let v = model.velocity_mm_s(s).dot(&current.sample(s).frame.d1);
            assert!((v - rate).abs() < 0.1 * rate, "{v} mm/s at s = {s}");
        }
        (current, model, case.base_force_n, case.friction_n)
    }

    #[test]
    fn friction_along_the_material_velocity_recovers_the_port_force() {
        let (current, model, truth, friction_truth) =
            pushed(&[(35.0, 0.3, 0.5), (60.0, 0.15, 2.0)], 0.3, None);
        let frictionless = balance::estimate(&current, &BalanceOptions::new(EI, 0.0));
        let with = balance::estimate(
            &current,
            &BalanceOptions {
                friction: Some(model),
                ..BalanceOptions::new(EI, 0.0)
            },
        );
        let before = (frictionless.base_force_n - truth).norm();
        let after = (with.base_force_n - truth).norm();
        eprintln!(
            "friction: truth {:.3} N (friction {:.3} N); frictionless error {before:.4} N, with friction {after:.4} N, friction estimated {:.3} N",
            truth.norm(),
            friction_truth.norm(),
            with.friction_n.norm()
        );
        for c in &with.contacts {
            eprintln!("  s {:.3} force {:?}", c.s, c.force_n);
        }
        for c in &frictionless.contacts {
            eprintln!("  frictionless s {:.3} force {:?}", c.s, c.force_n);
        }
        assert!(
            after < 0.25 * before,
            "{after} N against {before} N without"
        );
        assert!((with.friction_n - friction_truth).norm() < 0.3 * friction_truth.norm());
    }

    /// Mean port-force error of a method without and with the friction
    /// model over pushed frames with stereo noise (four seeds each of one
    /// and two contacts), N; and the mean error of the friction it
    /// estimated relative to the true friction.
    fn with_and_without(
        method: &str,
        estimate: impl Fn(&Shape, Option<Friction>) -> crate::estimate::ForceEstimate,
    ) -> (f64, f64, f64) {
        let specs = [
            &[(60.0, 0.3, 0.0)][..],
            &[(35.0, 0.3, 0.5), (60.0, 0.15, 2.0)][..],
        ];
        let (mut before, mut after, mut friction_error, mut n) = (0.0, 0.0, 0.0, 0.0);
        for spec in specs {
            for seed in 0..4 {
                let (current, model, truth, friction_truth) = pushed(spec, 0.3, Some(seed));
                let frictionless = estimate(&current, None);
                let with = estimate(&current, Some(model));
                let (b, a) = (
                    (frictionless.base_force_n - truth).norm(),
                    (with.base_force_n - truth).norm(),
                );
                eprintln!(
                    "{method} {spec:?} seed {seed}: truth {:.3} N (friction {:.3} N); error frictionless {b:.4} N ({} contacts), with friction {a:.4} N ({} contacts, friction {:.3} N)",
                    truth.norm(),
                    friction_truth.norm(),
                    frictionless.contacts.len(),
                    with.contacts.len(),
                    with.friction_n.norm()
                );
                before += b;
                after += a;
                friction_error += (with.friction_n - friction_truth).norm() / friction_truth.norm();
                n += 1.0;
            }
        }
        eprintln!(
            "{method}: mean port-force error {:.4} N frictionless, {:.4} N with friction; friction off by {:.0} %",
            before / n,
            after / n,
            100.0 * friction_error / n
        );
        (before / n, after / n, friction_error / n)
    }

    #[test]
    fn ifem_with_friction_recovers_the_port_force() {
        use crate::estimate::ifem::{self, IfemOptions};
        let (before, after, friction_error) = with_and_without("ifem", |shape, f| {
            ifem::estimate(
                shape,
                &IfemOptions {
                    friction: f,
                    ..IfemOptions::new(EI, 0.0)
                },
            )
        });
        assert!(after < 0.5 * before, "{after} N against {before} N without");
        assert!(friction_error < 0.35, "{friction_error}");
    }

    // Measured: 0.162 -> 0.093 N, friction off by 28 % (the two-contact
    // frames mostly read as one contact under the noise: the rest).
    #[test]
    fn icord_with_friction_recovers_the_port_force() {
        use crate::estimate::icord::{self, IcordOptions};
        let (before, after, friction_error) = with_and_without("icord", |shape, f| {
            icord::estimate(
                shape,
                &IcordOptions {
                    friction: f,
                    ..IcordOptions::new(EI, 0.0)
                },
            )
        });
        assert!(after < 0.7 * before, "{after} N against {before} N without");
        assert!(friction_error < 0.35, "{friction_error}");
    }

    #[test]
    fn balance_with_friction_recovers_the_port_force_under_noise() {
        let (before, after, friction_error) = with_and_without("balance", |shape, f| {
            balance::estimate(
                shape,
                &BalanceOptions {
                    friction: f,
                    ..BalanceOptions::new(EI, 0.0)
                },
            )
        });
        assert!(after < 0.5 * before, "{after} N against {before} N without");
        assert!(friction_error < 0.35, "{friction_error}");
    }

    #[test]
    fn a_still_catheter_has_no_kinetic_friction() {
        let c = loaded_catheter(60.0, EI, &[(60.0, 0.2, 0.0)], None, 400, 0).unwrap();
        let shape = fit(&c.points_mm, &FitOptions::default()).unwrap();
        let model = Friction::from_frames(0.3, &shape, &shape, 0.05, None).unwrap();
        let d1 = shape.sample(1.0).frame.d1;
        assert_eq!(
            model.force_n(1.0, &d1, &Vector3::new(0.0, 0.2, 0.0)),
            Vector3::zeros()
        );
        assert!(Friction::from_frames(0.3, &shape, &shape, 0.0, None).is_none());
    }

    #[test]
    fn dahl_state_keeps_the_old_direction_until_the_slack_is_taken_up() {
        let mut state = DahlState::new();
        let kinetic_n = 1.5;
        let release_mm = kinetic_n / SLACK_STIFFNESS_N_PER_MM;
        // The first motion is taken as developed: no turn.
        assert_eq!(state.advance(1.0, kinetic_n), 0.0);
        assert_eq!(state.developed(), Some(1.0));
        // A retraction of one release length: z - (-1) shrinks by e.
        let turned = state.advance(-release_mm, kinetic_n);
        let z = state.developed().unwrap();
        assert!((z - (-1.0 + 2.0 * (-1.0f64).exp())).abs() < 1e-12, "{z}");
        assert!((turned - (1.0 - z)).abs() < 1e-12);
        // Exact in the step: two half steps are one step.
        let (mut a, mut b) = (state, state);
        a.advance(-3.0, kinetic_n);
        b.advance(-1.5, kinetic_n);
        b.advance(-1.5, kinetic_n);
        assert!((a.developed().unwrap() - b.developed().unwrap()).abs() < 1e-12);
        // Less friction pushed against, less slack: it turns sooner.
        let mut light = state;
        light.advance(-3.0, 0.2 * kinetic_n);
        assert!(light.developed().unwrap() < a.developed().unwrap());
        // A push after the pull turns it within a few take-up lengths.
        let mut pushed = a;
        pushed.advance(5.0 * TAKE_UP_MM, kinetic_n);
        assert!(pushed.developed().unwrap() > 0.98);
        // Nothing moves it but travel.
        let before = pushed;
        assert_eq!(pushed.advance(0.0, kinetic_n), 0.0);
        assert_eq!(pushed.advance(f64::NAN, kinetic_n), 0.0);
        assert_eq!(pushed, before);
    }

    #[test]
    fn a_retracted_catheter_keeps_the_pushs_friction_where_it_slides_with_the_encoder() {
        // The same shape twice, retracted 1 mm between them: the material
        // slides back along the whole rod.
        let c = loaded_catheter(60.0, EI, &[(60.0, 0.2, 0.0)], None, 400, 0).unwrap();
        let shape = fit(&c.points_mm, &FitOptions::default()).unwrap();
        let d1 = shape.sample(0.5).frame.d1;
        let model = Friction::from_frames(0.3, &shape, &shape, 0.05, Some(-1.0)).unwrap();
        // Without a state: the kinetic friction against the sliding.
        assert!((model.signed_mu(0.5, &d1) + 0.3).abs() < 1e-12);
        let mut state = DahlState::new();
        state.advance(50.0, 1.5);
        state.advance(-1.0, 1.5);
        let z = state.developed().unwrap();
        let turned = model.clone().with_dahl(&state, -1.0);
        // Just after the push, still most of its friction the old way.
        assert!(z > 0.8, "{z}");
        assert!((turned.signed_mu(0.5, &d1) - 0.3 * z).abs() < 1e-12);
        // Without the encoder's travel the state says nothing.
        assert!((model.with_dahl(&state, 0.0).signed_mu(0.5, &d1) + 0.3).abs() < 1e-12);
    }
}
