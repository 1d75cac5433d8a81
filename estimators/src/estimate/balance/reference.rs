//! The centerline the balance is linearised about: the fit, or the rod a
//! selection describes.

use super::*;

/// The centerline the balance is linearised about: its stations (with the
/// moment measured there) and its geometry at any s.
pub(super) struct Reference<'a> {
    pub(super) balance: Balance,
    pub(super) station: Box<dyn Fn(f64) -> Station + 'a>,
    /// Per station, the fitted centerline less this one, mm (None: this is
    /// the fitted centerline).
    pub(super) shift_mm: Option<Vec<Vector3<f64>>>,
}

impl<'a> Reference<'a> {
    /// The fitted centerline, its moment EI u at the stations, or the
    /// mean over each station's cell ([`Balance::into_cell_means`]).
    pub(super) fn fit(
        shape: &'a Shape,
        ei: f64,
        tip_moment: &Vector3<f64>,
        s: (f64, f64),
        j: usize,
        cell_means: bool,
    ) -> Self {
        Reference {
            balance: {
                let at_stations = Balance::measure(shape, ei, tip_moment, s.0, s.1, j);
                if cell_means {
                    at_stations.into_cell_means(shape, ei, tip_moment)
                } else {
                    at_stations
                }
            },
            station: Box::new(move |sigma| Station::near(shape, sigma)),
            shift_mm: None,
        }
    }

    /// A solved rod from `like`'s first station to the tip: its own
    /// bending moment EI u (its elastic moment, and the rest moment
    /// `rest_nmm` from `rest_from_s`: so the loads and rest it was solved
    /// with balance it exactly), the stations at the same s as `like`'s.
    pub(super) fn rod(
        shape: &Shape,
        rod: RodSolution,
        tip_moment: &Vector3<f64>,
        like: &Balance,
        rest: Option<(f64, [f64; 2])>,
    ) -> Self {
        let length = shape.length_mm();
        let from = like.stations[0].s;
        let j = like.stations.len();
        let mut stations = Vec::with_capacity(j);
        let mut rhs = DVector::zeros(2 * j);
        let mut shift = Vec::with_capacity(j);
        for (k, fitted) in like.stations.iter().enumerate() {
            let (station, moment) = rod_station(&rod, fitted.s, from, length);
            let rest_here = rest.filter(|(from_s, _)| fitted.s >= *from_s);
            let [r2, r3] = rest_here.map_or([0.0; 2], |(_, r)| r);
            rhs[2 * k] = (moment - tip_moment).dot(&station.d2) + r2;
            rhs[2 * k + 1] = (moment - tip_moment).dot(&station.d3) + r3;
            shift.push(fitted.position - station.position);
            stations.push(station);
        }
        Reference {
            balance: Balance {
                stations,
                rhs,
                cells: None,
            },
            station: Box::new(move |sigma| rod_station(&rod, sigma, from, length).0),
            shift_mm: Some(shift),
        }
    }
}

/// The station at normalised arc length `sigma` of a catheter of
/// `length_mm` whose part from `from` is the rod (position by Hermite
/// interpolation, frame by slerp between nodes), and the rod's internal
/// moment there (linear between nodes), N*mm.
pub(super) fn rod_station(
    rod: &RodSolution,
    sigma: f64,
    from: f64,
    length_mm: f64,
) -> (Station, Vector3<f64>) {
    let s = ((sigma - from) * length_mm).clamp(0.0, *rod.s_mm.last().expect("nodes"));
    let k = rod
        .s_mm
        .partition_point(|&x| x <= s)
        .clamp(1, rod.s_mm.len() - 1);
    let (s0, s1) = (rod.s_mm[k - 1], rod.s_mm[k]);
    let t = if s1 > s0 {
        ((s - s0) / (s1 - s0)).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let rotation = rod.rotation[k - 1].slerp(&rod.rotation[k], t);
    let moment = rod.moment_nmm[k - 1] * (1.0 - t) + rod.moment_nmm[k] * t;
    (
        Station {
            s: sigma,
            position: rod.position_at(s),
            d2: rotation * Vector3::y(),
            d3: rotation * Vector3::z(),
        },
        moment,
    )
}

/// The rod a selection describes: the fitted catheter from the balance's
/// first station (the port, or `FIT_END_MM` past it with the port free)
/// clamped at the model's pose there, under its contact forces as dead
/// loads (and the tip moment).
pub(super) fn loaded_rod(
    shape: &Shape,
    reference: &Reference,
    selection: &Selection,
    ei: f64,
    tip_moment: &Vector3<f64>,
    rest: Option<(f64, [f64; 2])>,
) -> Option<RodSolution> {
    let base = reference.balance.stations[0];
    let from = base.s;
    let tangent = base.d2.cross(&base.d3);
    let PortPose {
        position_mm: position,
        tangent: d1,
    } = model_base(reference, selection)?;
    // The misfit's rigid motions move the loaded rod as a whole, its
    // contact forces (normal to it) with it: the tilt turns them too. The
    // material frame starts on the reference's (a rest curvature's plane
    // is given in it).
    let tilt = Rotation3::rotation_between(&tangent, &d1).unwrap_or_else(Rotation3::identity);
    let rotation = tilt * Rotation3::from_basis_unchecked(&[tangent, base.d2, base.d3]);
    let length = shape.length_mm();
    let rod_length = length * (1.0 - from);
    let forces: Vec<Vector3<f64>> = selection.forces().iter().map(|f| tilt * f).collect();
    let loads = RodLoads {
        points: selection
            .loci
            .iter()
            .zip(&forces)
            .map(|(&sigma, force_n)| PointLoad {
                s_mm: ((sigma - from) * length).clamp(0.0, rod_length),
                force_n: *force_n,
            })
            .collect(),
        tip_moment_nmm: *tip_moment,
        ..RodLoads::default()
    };
    // The shooting starts from the loads' moment about the base on the
    // reference (tilted like them): nearly the solution.
    let guess = selection
        .stations
        .iter()
        .zip(&forces)
        .map(|(st, f)| (tilt * (st.position - base.position)).cross(f))
        .sum::<Vector3<f64>>()
        + tip_moment;
    let props = RodProperties {
        length_mm: rod_length,
        ei_nmm2: ei,
        gj_nmm2: ei / 1.395,
    };
    let rest = rest.map(|(from_s, [r2, r3])| RestCurvature {
        from_s_mm: ((from_s - from) * length).clamp(0.0, rod_length),
        u0_per_mm: Vector3::new(0.0, r2 / ei, r3 / ei),
    });
    let rod = solve_clamped_from(
        &props,
        position,
        rotation,
        &loads,
        ROD_STEPS,
        Some(guess),
        rest.as_ref(),
    )
    .ok()?;
    rod.position_mm
        .iter()
        .all(|p| p.iter().all(|c| c.is_finite()))
        .then_some(rod)
}
