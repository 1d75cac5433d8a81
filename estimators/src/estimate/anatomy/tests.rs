use super::*;
use crate::shape::{fit, FitOptions};

/// A straight tube of radius 5 mm along z from the origin (the port).
fn tube() -> VesselTree {
    VesselTree::tube(vec![[0.0, 0.0, -10.0, 5.0], [0.0, 0.0, 400.0, 5.0]])
}

/// A catheter (radius 1 mm) lying along the tube's +x wall from z = 100 mm
/// (clearance gap 0 there), leaving the port on the axis.
fn along_the_wall(shift: &Vector3<f64>) -> Shape {
    let points: Vec<[f64; 3]> = (0..=300)
        .map(|k| {
            let z = k as f64;
            let u = (z / 100.0).min(1.0);
            let x = 4.0 * u * u * (3.0 - 2.0 * u);
            let p = Vector3::new(x, 0.0, z) + shift;
            [p.x, p.y, p.z]
        })
        .collect();
    fit(&points, &FitOptions::default()).unwrap()
}

#[test]
fn a_wall_is_in_reach_where_the_catheter_lies_on_it_and_pushes_inward() {
    let anatomy = Anatomy::new(tube(), 1.0, RegistrationPrior::from_rms(0.0, 0.0));
    let shape = along_the_wall(&Vector3::zeros());
    let sites = anatomy.sites(&shape).expect("the model holds the catheter");
    // On the axis near the port no wall is in reach; on the wall it is,
    // pushing towards -x.
    assert!(!sites.at(0.0).reach);
    let on_wall = sites.at(0.8);
    assert!(on_wall.reach);
    assert!((on_wall.inward - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-3);
    let share = sites.reach_share();
    assert!(share > 0.6 && share < 0.85, "{share}");
    // The force axes there: along -x at full scale, across it scaled.
    let (d2, d3) = (Vector3::x(), Vector3::y());
    let (along, across) = sites.force_axes(0.8, &d2, &d3);
    assert!((along - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-3);
    assert!((across.norm() - ACROSS_WALL_SCALE).abs() < 1e-9);
    assert!(across.dot(&along).abs() < 1e-9);
    let (off2, off3) = sites.force_axes(0.0, &d2, &d3);
    assert!((off2.norm() - OFF_WALL_SCALE).abs() < 1e-9);
    assert!((off3.norm() - OFF_WALL_SCALE).abs() < 1e-9);
}

/// The model registered 1.5 mm off (the catheter would leave the lumen by
/// that much): pooled centerlines pull the correction back across the wall
/// they lie on, as little as the prior allows (the centerlines only say
/// which side the wall is on: the cheapest correction that holds them, a
/// translation and a rotation about the port, may move a wall further
/// where it is not touched).
#[test]
fn the_registration_is_refined_from_the_centerlines() {
    let offset = Vector3::new(1.5, 0.0, 0.0);
    let shape = along_the_wall(&offset);
    let mut anatomy = Anatomy::new(tube(), 1.0, RegistrationPrior::from_rms(1.0, 1.0));
    let gaps = |a: &Anatomy| -> Vec<f64> {
        shape.samples(31)[10..]
            .iter()
            .map(|x| a.gap(&x.position_mm).0)
            .collect()
    };
    assert!(gaps(&anatomy).iter().all(|g| (g - 1.5).abs() < 0.05));
    for _ in 0..(3 * POOL_EVERY_FRAMES) {
        anatomy.observe(&shape);
    }
    for g in gaps(&anatomy) {
        assert!((-2.5..0.3).contains(&g), "gap {g} mm after the refinement");
    }
    let (t, w) = anatomy.correction();
    assert!(t.norm() < 1.0 && w.norm() < 0.03, "t {t:?} mm, w {w:?} rad");
    assert!(anatomy.plausible());
    assert!(anatomy.sites(&shape).unwrap().at(0.8).reach);
}

/// A model that does not hold the catheter (8 mm off, a millimetre
/// declared) is not used, and balance reads the frame as without one.
#[test]
fn a_wrong_model_is_not_used() {
    use crate::estimate::balance::{self, BalanceOptions};
    use crate::estimate::session::{Session, SessionMethod};
    let shape = along_the_wall(&Vector3::new(8.0, 0.0, 0.0));
    let mut anatomy = Anatomy::new(tube(), 1.0, RegistrationPrior::from_rms(1.0, 1.0));
    anatomy.observe(&shape);
    assert!(anatomy.sites(&shape).is_none());
    assert!(!anatomy.plausible());
    let ei = 715.7;
    let mut with_model = Session::new(SessionMethod::Balance, ei, 0.03);
    with_model.anatomy = Some(anatomy);
    let plain = balance::estimate(&shape, &BalanceOptions::new(ei, 0.03));
    assert_eq!(with_model.estimate(&shape, 0.0, None, None), plain);
}
