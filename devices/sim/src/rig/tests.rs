//! Checks of the rig's forward model against closed-form cases and against
//! the estimators' independent shooting solver.

use super::catheter_sim::{CatheterInPhantom, Friction, SimConfig};
use super::phantom::{self, Phantom};
use estimators::catheter::Catheter;
use estimators::rod::{solve_clamped, RodLoads, RodProperties};
use nalgebra::{Rotation3, Vector3};
use std::f64::consts::FRAC_PI_2;
use std::sync::Arc;

fn runway() -> Catheter {
    Catheter::builtin("runway-6fr").unwrap()
}

fn phantom(vessel: Vec<[f64; 4]>) -> Arc<Phantom> {
    Arc::new(Phantom::tube(vessel))
}

/// A tube up the z axis for `straight_mm`, a 90 degree arc of radius
/// `bend_mm` towards +x, then straight along x for `exit_mm`.
fn bent_tube(radius_mm: f64, straight_mm: f64, bend_mm: f64, exit_mm: f64) -> Arc<Phantom> {
    let mut points = vec![[0.0, 0.0, -20.0, radius_mm]];
    let mut z = 0.0;
    while z < straight_mm {
        points.push([0.0, 0.0, z, radius_mm]);
        z += 10.0;
    }
    for k in 0..=18 {
        let a = FRAC_PI_2 * k as f64 / 18.0;
        points.push([
            bend_mm * (1.0 - a.cos()),
            0.0,
            straight_mm + bend_mm * a.sin(),
            radius_mm,
        ]);
    }
    let mut x = bend_mm + 10.0;
    while x <= bend_mm + exit_mm {
        points.push([x, 0.0, straight_mm + bend_mm, radius_mm]);
        x += 10.0;
    }
    phantom(points)
}

#[test]
fn cantilever_with_a_tip_load_matches_beam_theory_and_the_shooting_solver() {
    let catheter = runway();
    let ei = catheter.bending_stiffness_nmm2();
    let wide = phantom(vec![[0.0, 0.0, -20.0, 2000.0], [0.0, 0.0, 400.0, 2000.0]]);
    let length = 200.0;
    for alpha in [0.1, 1.0, 3.0] {
        // alpha = P L^2 / EI.
        let load = Vector3::new(alpha * ei / (length * length), 0.0, 0.0);
        let config = SimConfig {
            tip_load_n: load,
            friction: Friction::NONE,
            node_spacing_mm: 2.5,
            ..SimConfig::default()
        };
        let mut sim = CatheterInPhantom::new(wide.clone(), &catheter, config, length).unwrap();
        // From straight under the full load, Newton's capped steps may need
        // more than one step's iteration budget.
        let mut state = sim.step(length, 0.0).unwrap();
        for _ in 0..5 {
            if state.converged {
                break;
            }
            state = sim.step(length, 0.0).unwrap();
        }
        assert!(
            state.converged,
            "alpha {alpha}: residual {} N",
            state.residual_n
        );
        let tip = sim.tip_mm();
        let props = RodProperties {
            length_mm: length,
            ei_nmm2: ei,
            gj_nmm2: ei / 1.395,
        };
        let base = Rotation3::rotation_between(&Vector3::x(), &Vector3::z()).unwrap();
        let loads = RodLoads {
            tip_force_n: load,
            ..RodLoads::default()
        };
        let shooting = solve_clamped(&props, Vector3::zeros(), base, &loads, 400).unwrap();
        let expected = *shooting.position_mm.last().unwrap();
        let error = (tip - expected).norm();
        assert!(
            error < 0.005 * length,
            "alpha {alpha}: tip {tip:?} vs shooting {expected:?} ({error:.3} mm)"
        );
        if alpha == 0.1 {
            let linear = load.x * length.powi(3) / (3.0 * ei);
            assert!((tip.x / linear - 1.0).abs() < 0.02, "{} vs {linear}", tip.x);
        }
        if alpha == 1.0 {
            // Bisshopp & Drucker (1945): PL^2/EI = 1 gives a tip deflection of 0.3017 L.
            assert!(
                (tip.x / length - 0.3017).abs() < 0.003,
                "{}",
                tip.x / length
            );
        }
    }
}

#[test]
fn pushed_into_a_straight_tube_the_catheter_stays_straight_and_free() {
    let tube = phantom(vec![[0.0, 0.0, -20.0, 3.0], [0.0, 0.0, 500.0, 3.0]]);
    let mut sim = CatheterInPhantom::new(tube, &runway(), SimConfig::default(), 20.0).unwrap();
    let mut state = None;
    for k in 1..=40 {
        state = Some(sim.step(20.0 + 7.0 * k as f64, 0.0).unwrap());
    }
    let state = state.unwrap();
    assert!(state.contacts.is_empty());
    assert!(state.base_force_n.norm() < 1e-4, "{:?}", state.base_force_n);
    assert!((sim.tip_mm() - Vector3::new(0.0, 0.0, 300.0)).norm() < 0.01);
}

#[test]
fn pulled_through_a_frictionless_bend_the_port_holds_exactly_the_tip_load() {
    // Energy balance: with no friction and a steady shape, feeding dl through
    // the port moves the tip load by dl, so the port holds back exactly |F|.
    let tube = bent_tube(1.07 + 0.5, 100.0, 60.0, 300.0);
    let load = 10.0;
    let config = SimConfig {
        tip_load_n: Vector3::new(load, 0.0, 0.0),
        friction: Friction::NONE,
        ..SimConfig::default()
    };
    let mut sim = CatheterInPhantom::new(tube, &runway(), config, 50.0).unwrap();
    let mut state = None;
    for k in 1..=60 {
        state = Some(sim.step(50.0 + 4.0 * k as f64, 0.0).unwrap());
    }
    let state = state.unwrap();
    assert!(state.converged, "residual {}", state.residual_n);
    assert!(
        (state.axial_force_n + load).abs() < 0.01 * load,
        "axial {}",
        state.axial_force_n
    );
    // Equilibrium: port + wall + tip load = 0.
    let balance = state.base_force_n - state.phantom_force_n + Vector3::new(load, 0.0, 0.0);
    assert!(balance.norm() < 1e-3, "{balance:?}");
    // Inside the arc the catheter takes the tube's curvature.
    let c = &state.centerline_mm;
    let mid = c
        .iter()
        .enumerate()
        .min_by(|a, b| {
            let d = |p: &Vector3<f64>| {
                (p - Vector3::new(
                    60.0 * (1.0 - 0.5f64.sqrt()),
                    0.0,
                    100.0 + 60.0 * 0.5f64.sqrt(),
                ))
                .norm()
            };
            d(a.1).total_cmp(&d(b.1))
        })
        .unwrap()
        .0;
    let (a, b, p) = (c[mid - 1], c[mid + 1], c[mid]);
    let turn = (p - a).normalize().dot(&(b - p).normalize()).acos();
    let curvature = turn / (0.5 * ((p - a).norm() + (b - p).norm()));
    assert!(
        (curvature * 60.0 - 1.0).abs() < 0.05,
        "curvature {curvature} vs 1/60"
    );
}

#[test]
fn pulled_through_a_bend_with_friction_follows_the_capstan_law() {
    // A tensioned rod sliding round a 90 degree bend: the port holds back
    // F exp(-mu pi/2) (capstan, friction helps the port); bending adds the
    // friction of the concentrated forces where the arc begins and ends
    // (about EI / (R sqrt(EI/F)) = 1.4 N each here, i.e. 3 % of F at mu = 0.1).
    let tube = bent_tube(1.07 + 0.5, 100.0, 60.0, 300.0);
    let load = 10.0;
    let mu = 0.1;
    let config = SimConfig {
        tip_load_n: Vector3::new(load, 0.0, 0.0),
        friction: Friction {
            mu_static: mu,
            mu_kinetic: mu,
        },
        ..SimConfig::default()
    };
    let mut sim = CatheterInPhantom::new(tube, &runway(), config, 50.0).unwrap();
    let mut state = None;
    for k in 1..=60 {
        state = Some(sim.step(50.0 + 4.0 * k as f64, 0.0).unwrap());
    }
    let state = state.unwrap();
    let capstan = load * (-mu * FRAC_PI_2).exp();
    assert!(
        ((-state.axial_force_n) / capstan - 1.0).abs() < 0.05,
        "axial {} vs capstan {capstan}",
        state.axial_force_n
    );
    assert!(state.contacts.iter().any(|c| c.slipping));
    let balance = state.base_force_n - state.phantom_force_n + Vector3::new(load, 0.0, 0.0);
    assert!(balance.norm() < 1e-3, "{balance:?}");
}

#[test]
fn a_pre_curved_tip_bends_towards_its_director_and_turns_with_the_robot() {
    use super::catheter_sim::TipCurve;
    let wide = phantom(vec![[0.0, 0.0, -20.0, 2000.0], [0.0, 0.0, 400.0, 2000.0]]);
    let config = SimConfig {
        tip_curve: Some(TipCurve {
            length_mm: 30.0,
            angle_deg: 60.0,
        }),
        ..SimConfig::default()
    };
    let mut sim = CatheterInPhantom::new(wide, &runway(), config, 100.0).unwrap();
    for rotation in [0.0, 90.0, 200.0] {
        let state = sim.step(100.0, rotation).unwrap();
        let bend = sim.tip_bend_direction();
        let tip = sim.tip_direction();
        // The free tip turns by the curve's 60 degrees, towards its director:
        // its last edge is the curve's chord over it, so it lies along the
        // tangent half an edge from the tip, 2 deg/mm short of the 60.
        let n = state.centerline_mm.len();
        let tip_edge_mm = (state.centerline_mm[n - 1] - state.centerline_mm[n - 2]).norm();
        let expected = 60.0 - 2.0 * 0.5 * tip_edge_mm;
        let turned = tip.dot(&Vector3::z()).acos().to_degrees();
        assert!(
            (turned - expected).abs() < 1.0,
            "turned {turned}, expected {expected}"
        );
        let sideways = (tip - Vector3::z() * tip.z).normalize();
        let port_bend = (bend - tip * tip.dot(&bend)).normalize();
        let _ = port_bend;
        let lateral = (sim.tip_mm() - Vector3::new(0.0, 0.0, sim.tip_mm().z)).normalize();
        assert!(
            lateral.dot(&sideways) > 0.99,
            "rotation {rotation}: tip at {:?} going {sideways:?}, director {bend:?}",
            sim.tip_mm()
        );
        // The director at the tip is the curvature direction there: it points
        // the way the tip has turned, after the robot's rotation.
        let expected =
            nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), rotation.to_radians())
                * Vector3::x();
        assert!(
            sideways.dot(&expected) > 0.99,
            "rotation {rotation}: tip goes {sideways:?}, director {bend:?}"
        );
    }
}

/// A scenario run as `serve` and `simulate` make it (RigSettings), seed 1.
fn scenario_run(id: &str, friction: Friction) -> super::scenario::ScenarioRun {
    let mut settings = super::plugin::RigSettings::new(id, runway()).unwrap();
    settings.friction = friction;
    settings
        .scenario_run(&Arc::new(phantom::thesis()), 1)
        .unwrap()
}

/// One scenario run to its target: (insertion at arrival mm, peak N, mean N,
/// slip drops), checking convergence and the force balance on the way.
fn run_scenario(id: &str) -> (f64, f64, f64, usize) {
    let mut run = scenario_run(id, Friction::DRY);
    let mut forces = Vec::new();
    let mut worst_balance: f64 = 0.0;
    let mut worst_residual: f64 = 0.0;
    let mut unconverged = 0;
    while !run.operator.arrived() && run.t_s < 150.0 {
        let frame = run.next_frame().unwrap();
        // A frame whose Newton solve stalls on a wall crease is flagged in
        // the truth (`converged: false`); it stays far below the reference
        // sensor's 0.01 N resolution and is rare.
        worst_residual = worst_residual.max(frame.state.residual_n);
        unconverged += usize::from(!frame.state.converged);
        // The port and the wall balance (no other load on the catheter).
        if frame.state.converged {
            let balance = (frame.state.base_force_n - frame.state.phantom_force_n).norm();
            worst_balance = worst_balance.max(balance);
        }
        forces.push(frame.state.base_force_n.norm());
    }
    assert!(
        run.operator.arrived(),
        "{id}: the operator did not reach the target in 150 s"
    );
    assert!(
        unconverged * 100 <= forces.len(),
        "{id}: {unconverged} of {} frames unconverged",
        forces.len()
    );
    assert!(
        worst_balance < 2e-3,
        "{id}: port and wall forces differ by {worst_balance} N"
    );
    // Frames that do not converge are flagged in the truth; they are rare
    // and their residual stays below 0.2 N.
    assert!(worst_residual < 0.2, "{id}: residual {worst_residual} N");
    eprintln!(
        "{id}: {unconverged} of {} frames unconverged, worst residual {worst_residual:.2e} N",
        forces.len()
    );
    let peak = forces.iter().cloned().fold(0.0, f64::max);
    let mean = forces.iter().sum::<f64>() / forces.len() as f64;
    // Stick-slip: sudden drops of the force while the robot pushes on.
    let drops = forces.windows(2).filter(|w| w[0] - w[1] > 0.03).count();
    (run.sim.inserted_mm(), peak, mean, drops)
}

#[test]
fn the_three_cannulations_reach_their_targets_with_plausible_stick_slip_forces() {
    // Thesis Sec. 4.3.4 and Table 4.4 on its phantom: insertion to the target
    // LSA 524 +- 12, BCA 566 +- 23, AA 573 +- 9 mm; peaks 1.53 / 1.65 / 1.28 N,
    // means 0.52 / 0.75 / 0.46 N, 4-7 peaks. Bands, not values: this is
    // another phantom (its path lengths are within 10 % of those; the
    // scripted operator pulls back and retries where a surgeon would).
    for (id, insertion) in [("lsa", 524.0), ("bca", 566.0), ("aa", 573.0)] {
        let (inserted, peak, mean, drops) = run_scenario(id);
        assert!(
            (inserted / insertion - 1.0).abs() < 0.15,
            "{id}: inserted {inserted} mm"
        );
        assert!((0.8..3.5).contains(&peak), "{id}: peak {peak} N");
        assert!((0.3..1.2).contains(&mean), "{id}: mean {mean} N");
        assert!(drops >= 3, "{id}: {drops} slip drops");
    }
}

#[test]
fn a_wet_phantom_needs_less_force_than_a_dry_one() {
    let mean_force = |friction| {
        let mut run = scenario_run("aa", friction);
        let mut sum = 0.0;
        for _ in 0..600 {
            sum += run.next_frame().unwrap().state.base_force_n.norm();
        }
        sum / 600.0
    };
    let (dry, wet) = (mean_force(Friction::DRY), mean_force(Friction::WET));
    assert!(wet < 0.6 * dry, "wet {wet} N vs dry {dry} N");
}
