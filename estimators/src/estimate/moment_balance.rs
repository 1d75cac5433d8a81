//! The measured side of the moment balance along the rod, shared by
//! `balance` and `icord` (NOTES.md: the well-posed form of iCORD's Eq.
//! 73-76): stations along the fitted centerline with their normal-plane
//! axes, the bending moment EI u there (less a known tip moment), the
//! effective sample size of the fit, and the assembly of the port's force,
//! moment and uncertainty from fitted loads.

use super::{Contact, ForceEstimate};
use crate::shape::{FittedModel, PointResidual, Shape};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Vector3};

/// A point on the fitted centerline with its normal-plane axes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Station {
    pub s: f64,
    pub position: Vector3<f64>,
    pub d2: Vector3<f64>,
    pub d3: Vector3<f64>,
}

impl Station {
    pub fn at(shape: &Shape, s: f64) -> Station {
        Station::of(shape.sample(s))
    }

    /// [`Station::at`] to 10 um along the curve ([`Shape::sample_near`]):
    /// the loci a search tries.
    pub fn near(shape: &Shape, s: f64) -> Station {
        Station::of(shape.sample_near(s))
    }

    fn of(x: crate::shape::ShapeSample) -> Station {
        Station {
            s: x.s,
            position: x.position_mm,
            d2: x.frame.d2,
            d3: x.frame.d3,
        }
    }
}

/// The evaluation stations and the measured moment's components there.
pub(crate) struct Balance {
    pub stations: Vec<Station>,
    /// Measured moment minus the known tip moment, as 2 J components
    /// (along d2, d3 of each station), N*mm.
    pub rhs: DVector<f64>,
}

impl Balance {
    /// J stations evenly over [s_min, s_max]: m = EI (u2 d2 + u3 d3) less
    /// the tip moment's components.
    pub fn measure(
        shape: &Shape,
        ei_nmm2: f64,
        tip_moment_nmm: &Vector3<f64>,
        s_min: f64,
        s_max: f64,
        j: usize,
    ) -> Balance {
        let mut stations = Vec::with_capacity(j);
        let mut rhs = DVector::zeros(2 * j);
        for k in 0..j {
            let s = s_min + (s_max - s_min) * k as f64 / (j - 1) as f64;
            let x = shape.sample(s);
            let (d2, d3, u) = (x.frame.d2, x.frame.d3, x.bending_u_per_mm);
            rhs[2 * k] = ei_nmm2 * u.y - tip_moment_nmm.dot(&d2);
            rhs[2 * k + 1] = ei_nmm2 * u.z - tip_moment_nmm.dot(&d3);
            stations.push(Station {
                s,
                position: x.position_mm,
                d2,
                d3,
            });
        }
        Balance { stations, rhs }
    }

    pub fn rows(&self) -> usize {
        self.rhs.len()
    }

    /// The 2 J moment components a point force `force_n` at `s`, `position`
    /// makes about the stations proximal of it (N*mm).
    pub fn point_force_moments(
        &self,
        s: f64,
        position: &Vector3<f64>,
        force_n: &Vector3<f64>,
    ) -> DVector<f64> {
        let mut moments = DVector::zeros(self.rows());
        for (row, st) in self.stations.iter().enumerate() {
            if s > st.s {
                let m = (position - st.position).cross(force_n);
                moments[2 * row] = m.dot(&st.d2);
                moments[2 * row + 1] = m.dot(&st.d3);
            }
        }
        moments
    }
}

/// The 2 J x 2 block of one locus: normal components (n1, n2) of its force
/// and the moments they make about each station distal-ward.
pub(crate) fn point_load_columns(balance: &Balance, locus: &Station) -> DMatrix<f64> {
    let Station {
        s: sigma,
        position: c_i,
        d2: n1,
        d3: n2,
    } = *locus;
    let j = balance.stations.len();
    let mut block = DMatrix::zeros(2 * j, 2);
    for (row, station) in balance.stations.iter().enumerate() {
        let (s, c_j, d2, d3) = (station.s, station.position, station.d2, station.d3);
        if sigma <= s {
            continue;
        }
        let arm = c_i - c_j;
        for (col, n) in [n1, n2].iter().enumerate() {
            let moment = arm.cross(n);
            block[(2 * row, col)] = moment.dot(&d2);
            block[(2 * row + 1, col)] = moment.dot(&d3);
        }
    }
    block
}

/// Curvature a fitted centerline of stereo-noise points cannot resolve,
/// 1/mm: the ceiling of [`curvature_resolution_per_mm`].
pub(crate) const CURVATURE_RESOLUTION_PER_MM: f64 = 1e-4;

/// Curvature below which a fitted centerline says nothing, 1/mm: its
/// residual over the square of its resolved length scale,
/// r_rms (n_eff / L)^2, at most [`CURVATURE_RESOLUTION_PER_MM`] (stereo
/// noise reaches it) and at least 1e-8 / mm. A clean frame of a stiff
/// catheter bends by 1e-4 / mm under tens of mN: a fixed floor there would
/// hide every load.
pub(crate) fn curvature_resolution_per_mm(shape: &Shape) -> f64 {
    let scale = effective_samples(shape) / shape.length_mm();
    (shape.report.residual_rms_mm * scale * scale).clamp(1e-8, CURVATURE_RESOLUTION_PER_MM)
}

/// Smallest contact force reported, N (a tenth of the thesis's 0.1 N peak
/// threshold).
pub(crate) const MIN_CONTACT_FORCE_N: f64 = 0.01;

/// Effective number of independent observations: two bending components
/// per effective parameter of the shape fit.
pub(crate) fn effective_samples(shape: &Shape) -> f64 {
    let dof = match &shape.report.model {
        FittedModel::Bezier { degree, .. } => (*degree + 1) as f64,
        FittedModel::Composite { effective_dof, .. } => *effective_dof,
    };
    2.0 * dof.max(2.0)
}

/// Standard deviations a contact's force must exceed.
pub(crate) const SIGNIFICANCE: f64 = 3.0;

/// Which standard deviation a contact's force is tested against.
#[derive(Debug, Clone, Copy)]
pub(crate) enum ForceSpread {
    /// Along the force's own direction (its direction may be less certain
    /// than its size).
    AlongForce,
    /// Of both components together (the trace of its covariance).
    Total,
}

/// Whether every coefficient pair (one contact's two normal components) of
/// the least-squares solution `x` of design `a` is at least `min_force_n`
/// and exceeds `SIGNIFICANCE` standard deviations, `variance` the variance
/// of a row of `a`: a pair of large opposite forces that only fits noise is
/// not significant.
pub(crate) fn contacts_significant(
    a: &DMatrix<f64>,
    x: &DVector<f64>,
    variance: f64,
    spread: ForceSpread,
    min_force_n: f64,
) -> bool {
    contact_significance(a, x, variance, spread).is_some_and(|z| {
        z.iter()
            .enumerate()
            .all(|(k, z)| x[2 * k].hypot(x[2 * k + 1]) >= min_force_n && *z >= SIGNIFICANCE)
    })
}

/// Each contact's force in standard deviations (see
/// [`contacts_significant`]); None when the design is singular.
pub(crate) fn contact_significance(
    a: &DMatrix<f64>,
    x: &DVector<f64>,
    variance: f64,
    spread: ForceSpread,
) -> Option<Vec<f64>> {
    let p = x.len();
    let inverse = (a.transpose() * a).try_inverse()?;
    Some(
        (0..p / 2)
            .map(|k| {
                let f = x[2 * k].hypot(x[2 * k + 1]);
                let var = match spread {
                    ForceSpread::AlongForce => {
                        let (u, v) = (x[2 * k] / f.max(1e-300), x[2 * k + 1] / f.max(1e-300));
                        u * u * inverse[(2 * k, 2 * k)]
                            + 2.0 * u * v * inverse[(2 * k, 2 * k + 1)]
                            + v * v * inverse[(2 * k + 1, 2 * k + 1)]
                    }
                    ForceSpread::Total => inverse[(2 * k, 2 * k)] + inverse[(2 * k + 1, 2 * k + 1)],
                } * variance;
                f / var.max(1e-300).sqrt()
            })
            .collect(),
    )
}

/// Bayesian information criterion of a least-squares fit.
pub(crate) fn bic(rss: f64, n: f64, parameters: usize) -> f64 {
    n * (rss.max(1e-300) / n).ln() + parameters as f64 * n.ln()
}

/// Fitted loads, ready to be summed at the port.
pub(crate) struct FittedLoads {
    pub contacts: Vec<Contact>,
    /// Sum over the loads of their moment about the port, N*mm.
    pub moment_about_port_nmm: Vector3<f64>,
    /// The design matrix (2 J x p) the coefficients were solved with.
    pub design: DMatrix<f64>,
    /// Force on the catheter per unit of each coefficient (p vectors).
    pub unit_forces: Vec<Vector3<f64>>,
    /// Residual sum of squares, N^2*mm^2.
    pub rss: f64,
    /// Contacts at or beyond this s are the tip load.
    pub tip_from_s: f64,
    /// The moment-balance misfit to report, N*mm, when `rss` is not one
    /// (a method that fits positions); default sqrt(rss / rows).
    pub residual_nmm: Option<f64>,
    /// The variance of each design row, when the method knows it (in the
    /// design's units squared); None: estimated from `rss` over the fit's
    /// effective samples.
    pub row_variance: Option<f64>,
    /// The contacts' total kinetic friction (included in their forces), N.
    pub friction_n: Vector3<f64>,
}

/// The estimate from fitted loads: port force and moment by equilibrium,
/// the fit's uncertainty through the normal equations (inflated for the
/// correlated stations, `n_eff`) and the stiffness's in quadrature.
pub(crate) fn summarize(
    shape: &Shape,
    loads: FittedLoads,
    n_eff: f64,
    ei_rel_uncertainty: f64,
    tip_moment_nmm: &Vector3<f64>,
) -> ForceEstimate {
    let rows = loads.design.nrows().max(1);
    let scale = rows as f64 / n_eff;
    let total: Vector3<f64> = loads.contacts.iter().map(|c| c.force_n).sum();
    let base_force_n = -total;
    let port = shape.sample(0.0);
    let base_moment_nmm = -(loads.moment_about_port_nmm + tip_moment_nmm);
    let insertion_force_n = base_force_n.norm();
    let tip_force_n = loads
        .contacts
        .iter()
        .filter(|c| c.s >= loads.tip_from_s)
        .map(|c| c.force_n)
        .sum();
    let p = loads.design.ncols();
    let uncertainty_n = (p > 0).then(|| {
        let dof = (n_eff - p as f64).max(1.0);
        let sigma2 = loads.rss / scale / dof;
        let a = &loads.design;
        let covariance = (a.transpose() * a)
            .try_inverse()
            .map(|inv| inv * loads.row_variance.unwrap_or(sigma2 * scale))
            .unwrap_or_else(|| DMatrix::zeros(p, p));
        let direction = if insertion_force_n > 0.0 {
            base_force_n / insertion_force_n
        } else {
            Vector3::zeros()
        };
        // base = -sum(coefficient * unit force).
        let gradient = DVector::from_fn(p, |c, _| -direction.dot(&loads.unit_forces[c]));
        let fit_var = (gradient.transpose() * covariance * &gradient)[(0, 0)].max(0.0);
        (fit_var + (ei_rel_uncertainty * insertion_force_n).powi(2)).sqrt()
    });
    ForceEstimate {
        insertion_force_n,
        axial_force_n: base_force_n.dot(&port.frame.d1),
        base_force_n,
        base_moment_nmm,
        contacts: loads.contacts,
        tip_force_n,
        friction_n: loads.friction_n,
        residual_nmm: loads
            .residual_nmm
            .unwrap_or_else(|| (loads.rss / rows as f64).sqrt()),
        uncertainty_n,
    }
}

/// The balance's misfit measured where the noise is: in positions.
///
/// A moment misfit e(s) (model minus measured, N*mm, the 2 J rows of a
/// [`Balance`]) is a curvature misfit e / EI; integrated along the fitted
/// centerline it moves the centerline by, to first order,
///   dtheta(s) = int_0^s (e_2 d2 + e_3 d3) / EI ds',
///   dc(s)     = int_0^s dtheta x d1 ds',
/// plus the rigid motions a fitted centerline does not pin down: its port
/// position and its port tangent (three translations, two rotations about
/// the port's normal axes; a rotation about the port tangent is not free:
/// it would turn the bending plane and with it every force's direction).
/// Stereo noise is white in the points, not in their second derivative: a
/// fitted curvature is least certain exactly where a position is best
/// determined, so the balance is solved in this norm, not in the curvature
/// norm. The centerline it integrates along is the reference (the fitted
/// one, or a loaded rod); with [`PointOffsets`] the points' offsets from it
/// are added, so the misfit is the loaded rod's against the points (to
/// first order about the reference). Each station's change is measured in
/// its normal plane, the tip's along the curve too, whitened by the noise
/// ([`normal_plane_whitening`]).
pub(crate) struct PositionMetric {
    /// Rows of the metric: 3 per station (two normal-plane components and
    /// the tip's along the curve, zero elsewhere), and 5 of a port prior.
    rows: usize,
    /// Station spacing, mm.
    step_mm: f64,
    ei_nmm2: f64,
    tangents: Vec<Vector3<f64>>,
    normals: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// Per station, the map from a position change (world axes, mm) to
    /// its two misfit rows: its normal-plane components, the noise there
    /// whitened at its mean scale and weighted by the points the station
    /// stands for (see [`PositionMetric::new`]).
    projections: Vec<Matrix3<f64>>,
    /// Rows that observe something: two per station, three at the tip.
    observed_rows: usize,
    /// The points' mean offset from the fit in each station's cell,
    /// projected, whitened and weighted (3 J rows and the prior's zeros): what the
    /// fitted centerline missed of the points.
    point_offsets: Option<DVector<f64>>,
    /// Orthonormal basis of the free rigid motions (3 J x 5, or with the
    /// port's prior rows 3 J + 5 x 5).
    rigid: DMatrix<f64>,
    /// The free motions themselves (the rigid ones first: translations x,
    /// y, z, mm; tilts about the first station's d2, d3, rad).
    free_motions: DMatrix<f64>,
    /// The port prior's rows of the right-hand side: L rho_port.
    prior_rhs: Option<DVector<f64>>,
}

/// What is known of the port, where the catheter leaves its introducer: a
/// Gaussian prior on the fitted segment's pose at s = 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PortPrior {
    pub position_mm: Vector3<f64>,
    /// Unit tangent of the catheter at the port.
    pub tangent: Vector3<f64>,
    /// 1-sigma per axis, mm.
    pub position_sd_mm: f64,
    /// 1-sigma of each tilt of the tangent, rad.
    pub tangent_sd_rad: f64,
}

/// The fitted points gathered at the balance's stations: each point to the
/// station nearest its foot point in s (points beyond the first or last
/// station's half cell are left out: the balance does not model them).
pub(crate) struct PointOffsets {
    /// Whether these are the points (else the fitted centerline stands for
    /// them: zero offsets from it, every station weighed alike).
    pub from_points: bool,
    /// sqrt(n_k J / N): n_k points at station k of the N fitted.
    pub weights: Vec<f64>,
    /// Their mean offset from the reference centerline, mm (zero where
    /// n_k = 0).
    pub mean_mm: Vec<Vector3<f64>>,
}

impl PointOffsets {
    /// Offsets from the fitted centerline; None without points.
    pub fn bin(balance: &Balance, points: &[PointResidual]) -> Option<PointOffsets> {
        let j = balance.stations.len();
        if points.is_empty() || j < 2 {
            return None;
        }
        let (first, last) = (balance.stations[0].s, balance.stations[j - 1].s);
        let half = 0.5 * (last - first) / (j - 1) as f64;
        let mut counts = vec![0usize; j];
        let mut sums = vec![Vector3::zeros(); j];
        for point in points {
            if point.s < first - half || point.s > last + half {
                continue;
            }
            let k = (((point.s - first) / (2.0 * half)).round().max(0.0) as usize).min(j - 1);
            counts[k] += 1;
            sums[k] += point.residual_mm;
        }
        let total = points.len() as f64;
        Some(PointOffsets {
            from_points: true,
            weights: counts
                .iter()
                .map(|&n| (n as f64 * j as f64 / total).sqrt())
                .collect(),
            mean_mm: counts
                .iter()
                .zip(&sums)
                .map(|(&n, sum)| {
                    if n > 0 {
                        sum / n as f64
                    } else {
                        Vector3::zeros()
                    }
                })
                .collect(),
        })
    }

    /// The fitted centerline as the data: zero offsets at every station.
    pub fn of_fit(balance: &Balance) -> PointOffsets {
        let j = balance.stations.len();
        PointOffsets {
            from_points: false,
            weights: vec![1.0; j],
            mean_mm: vec![Vector3::zeros(); j],
        }
    }

    /// The offsets from another centerline, `shift_mm` per station the
    /// fitted one less it.
    pub fn shifted(&self, shift_mm: &[Vector3<f64>]) -> PointOffsets {
        PointOffsets {
            from_points: self.from_points,
            weights: self.weights.clone(),
            mean_mm: self
                .mean_mm
                .iter()
                .zip(shift_mm)
                .zip(&self.weights)
                .map(|((m, d), &w)| if w > 0.0 { m + d } else { Vector3::zeros() })
                .collect(),
        }
    }
}

/// The sd of the tip's position along the curve in units of the points'
/// noise: the fitted end is pinned by the last point (one noise sd) and the
/// fitted length, which the rod takes, is off by about as much (0.2 mm RMS
/// on the acceptance frames, noise 0.24 mm); 2 read them best (1.4 and 4
/// worse by 0.001-0.01 N).
const TIP_AXIAL_SD_PER_NOISE: f64 = 2.0;

/// The misfit rows of a position change at `station` (mm, world axes):
/// its components along d2 and d3, and a zero row (the tip's third row is
/// its position along the curve, set by [`PositionMetric::new`]). Along the
/// curve a point's position is not measured: its arc length is unknown,
/// and a fitted centerline's parametrisation differs from the rod's by up
/// to a few tenths of a mm; but the tip is where the catheter ends, and
/// with the port free nothing else pins the rod's axial position (a tip
/// load 2 mm short of the tip bends the rest alike).
/// Whitened by the noise there: sqrt(tr(Sigma) / 3) (N^T Sigma N)^(-1/2)
/// N^T, N = [d2 d3], so each row's variance is the mean per-axis noise's
/// and every direction is weighed by what it is worth (the least squares
/// solution is then the Gauss-Markov one); 1e-6 of the mean variance added
/// (a noise-free axis would get infinite weight); N^T alone for zero
/// noise.
fn normal_plane_whitening(station: &Station, covariance: &Matrix3<f64>) -> Matrix3<f64> {
    let normal_t = Matrix2x3::from_rows(&[station.d2.transpose(), station.d3.transpose()]);
    let mean = covariance.trace() / 3.0;
    let rows = if mean <= 0.0 {
        normal_t
    } else {
        // (S + f I)^(-1/2) in closed form: sqrt(M) = (M + sqrt(det M) I) /
        // sqrt(tr M + 2 sqrt(det M)) for a 2 x 2 positive definite M.
        let m = normal_t * covariance * normal_t.transpose() + Matrix2::identity() * (1e-6 * mean);
        let root_det = m.determinant().max(0.0).sqrt();
        let root = (m + Matrix2::identity() * root_det) / (m.trace() + 2.0 * root_det).sqrt();
        let inverse_root = root.try_inverse().unwrap_or_else(Matrix2::identity);
        inverse_root * mean.sqrt() * normal_t
    };
    Matrix3::from_rows(&[
        rows.row(0).into_owned(),
        rows.row(1).into_owned(),
        Vector3::zeros().transpose(),
    ])
}

/// An orthonormal basis of the columns' span: the QR's Q without the
/// columns of a zero (or dependent) one, whose direction would be arbitrary
/// (projecting an arbitrary direction out would remove signal).
fn orthonormal_span(columns: DMatrix<f64>) -> DMatrix<f64> {
    let qr = columns.qr();
    let r = qr.r();
    let q = qr.q();
    let diagonal: Vec<f64> = (0..r.nrows().min(r.ncols()))
        .map(|i| r[(i, i)].abs())
        .collect();
    let largest = diagonal.iter().copied().fold(0.0, f64::max);
    let kept: Vec<usize> = (0..diagonal.len())
        .filter(|&i| diagonal[i] > 1e-10 * largest)
        .collect();
    DMatrix::from_fn(q.nrows(), kept.len(), |row, c| q[(row, kept[c])])
}

/// The noise a position misfit is weighed by.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MisfitNoise {
    /// Variance of one misfit row, mm^2.
    pub row_variance_mm2: f64,
    /// The points' noise covariance, mm^2, world axes.
    pub covariance_mm2: Matrix3<f64>,
}

impl PositionMetric {
    /// `port`: a prior on the segment's pose at the first station (which
    /// must then be s = 0), weighed against rows of `noise`'s variance;
    /// None: the pose is free. Each station's position change becomes its
    /// normal-plane components whitened by `noise`'s covariance
    /// ([`normal_plane_whitening`]) and weighed by `points` (the data the
    /// misfit is against: the points binned at the stations, or the fitted
    /// centerline), and the tip's along the curve.
    pub fn new(
        balance: &Balance,
        length_mm: f64,
        ei_nmm2: f64,
        noise: &MisfitNoise,
        port: Option<&PortPrior>,
        nuisance_moments: Option<&DMatrix<f64>>,
        points: Option<&PointOffsets>,
    ) -> PositionMetric {
        let MisfitNoise {
            row_variance_mm2,
            covariance_mm2: ref noise_covariance_mm2,
        } = *noise;
        let j = balance.stations.len();
        let noise_sd_mm = (noise_covariance_mm2.trace() / 3.0).sqrt();
        let projections: Vec<Matrix3<f64>> = balance
            .stations
            .iter()
            .enumerate()
            .map(|(k, st)| {
                let weight = points.map_or(1.0, |p| p.weights[k]);
                let mut rows = weight * normal_plane_whitening(st, noise_covariance_mm2);
                if k == j - 1 {
                    // The tip along the curve: one observation of sd
                    // TIP_AXIAL_SD_PER_NOISE times the noise's.
                    let scale =
                        row_variance_mm2.sqrt() / (TIP_AXIAL_SD_PER_NOISE * noise_sd_mm).max(1e-12);
                    rows.set_row(2, &(st.d2.cross(&st.d3).transpose() * scale));
                }
                rows
            })
            .collect();
        let h = length_mm / (j - 1).max(1) as f64;
        let tangents = balance
            .stations
            .iter()
            .map(|st| st.d2.cross(&st.d3))
            .collect();
        let normals = balance.stations.iter().map(|st| (st.d2, st.d3)).collect();
        let base = balance.stations[0];
        let prior_rows = if port.is_some() { 5 } else { 0 };
        let mut rigid = DMatrix::zeros(3 * j + prior_rows, 5);
        for (k, station) in balance.stations.iter().enumerate() {
            let arm = station.position - base.position;
            let motions = [
                Vector3::x(),
                Vector3::y(),
                Vector3::z(),
                base.d2.cross(&arm),
                base.d3.cross(&arm),
            ];
            for (c, motion) in motions.iter().enumerate() {
                rigid
                    .fixed_view_mut::<3, 1>(3 * k, c)
                    .copy_from(&(projections[k] * motion));
            }
        }
        // The prior: rows L (rho - rho_port), L = sigma_row / sd, rho the
        // model's pose less the fitted one's (translation, tilts about the
        // port's d2 and d3).
        let prior_rhs = port.map(|prior| {
            let sigma = row_variance_mm2.sqrt();
            let tangent = base.d2.cross(&base.d3);
            let tilt = tangent.cross(&prior.tangent.normalize());
            let offset = prior.position_mm - base.position;
            let weights = [
                sigma / prior.position_sd_mm.max(1e-9),
                sigma / prior.tangent_sd_rad.max(1e-12),
            ];
            for c in 0..5 {
                rigid[(3 * j + c, c)] = weights[usize::from(c >= 3)];
            }
            DVector::from_fn(5, |c, _| {
                let rho = match c {
                    0..=2 => offset[c],
                    3 => tilt.dot(&base.d2),
                    _ => tilt.dot(&base.d3),
                };
                weights[usize::from(c >= 3)] * rho
            })
        });
        let point_offsets = points.map(|p| {
            let mut offsets = DVector::zeros(3 * j + prior_rows);
            for (k, mean) in p.mean_mm.iter().enumerate() {
                offsets
                    .fixed_rows_mut::<3>(3 * k)
                    .copy_from(&(projections[k] * mean));
            }
            offsets
        });
        let mut metric = PositionMetric {
            rows: 3 * j + prior_rows,
            observed_rows: 2 * j + 1,
            point_offsets,
            step_mm: h,
            ei_nmm2,
            prior_rhs,
            tangents,
            normals,
            projections,
            rigid: DMatrix::zeros(0, 0),
            free_motions: DMatrix::zeros(0, 0),
        };
        // Unknown moments of the rod itself (a pre-curved tip's rest
        // curvature in an unknown plane) are free like the rigid motions.
        if let Some(extra) = nuisance_moments {
            let columns = metric.integrate(extra);
            rigid = rigid.resize_horizontally(5 + columns.ncols(), 0.0);
            rigid.columns_mut(5, columns.ncols()).copy_from(&columns);
        }
        metric.rigid = orthonormal_span(rigid.clone());
        metric.free_motions = rigid;
        metric
    }

    /// The free motions that best fit a model whose moments less the
    /// measured ones are `misfit_nmm` (2 J rows): the port's translation,
    /// mm, and tilts about the first station's d2 and d3, rad, then the
    /// nuisance moments' coefficients; zeros when they are not determined.
    pub fn pose_correction(&self, misfit_nmm: &DVector<f64>) -> Vec<f64> {
        let e = DMatrix::from_column_slice(misfit_nmm.len(), 1, misfit_nmm.as_slice());
        let mut d = self.integrate(&e).column(0).into_owned();
        if let Some(offsets) = &self.point_offsets {
            d -= offsets;
        }
        if let Some(prior) = &self.prior_rhs {
            let mut rows = d.rows_mut(self.rows - 5, 5);
            rows -= prior;
        }
        let b = DMatrix::from_column_slice(d.len(), 1, (-d).as_slice());
        let n = self.free_motions.ncols();
        crate::shape::lstsq::solve_qr(self.free_motions.clone(), b)
            .map_or_else(|| vec![0.0; n], |x| x.column(0).iter().copied().collect())
    }

    /// Rows that observe the points (the rest are zero or the prior's).
    pub fn observed_rows(&self) -> usize {
        self.observed_rows
    }

    /// Position change (3 J rows, mm) of each moment column (2 J rows,
    /// N*mm), rigid motions projected out.
    pub fn positions(&self, moments: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = self.integrate(moments);
        let projection = self.rigid.transpose() * &out;
        out -= &self.rigid * projection;
        out
    }

    /// dc of each moment column, as misfit rows (3 J and the prior's zero
    /// rows), not projected.
    fn integrate(&self, moments: &DMatrix<f64>) -> DMatrix<f64> {
        let j = self.tangents.len();
        let h = self.step_mm;
        let mut out = DMatrix::zeros(self.rows, moments.ncols());
        for col in 0..moments.ncols() {
            let mut theta = Vector3::zeros();
            let mut c = Vector3::zeros();
            let mut previous_rate = Vector3::zeros();
            let mut previous_slope = Vector3::zeros();
            for k in 0..j {
                let (d2, d3) = self.normals[k];
                let rate =
                    (d2 * moments[(2 * k, col)] + d3 * moments[(2 * k + 1, col)]) / self.ei_nmm2;
                if k > 0 {
                    theta += 0.5 * (previous_rate + rate) * h;
                }
                let slope = theta.cross(&self.tangents[k]);
                if k > 0 {
                    c += 0.5 * (previous_slope + slope) * h;
                }
                previous_rate = rate;
                previous_slope = slope;
                out.fixed_view_mut::<3, 1>(3 * k, col)
                    .copy_from(&(self.projections[k] * c));
            }
        }
        out
    }

    /// The right-hand side of the misfit from the measured moments (less
    /// any known loads' moments): their positions, with the port prior's
    /// rows when there is one, rigid motions projected out.
    pub fn positions_of(&self, moments: &DVector<f64>) -> DVector<f64> {
        let m = DMatrix::from_column_slice(moments.len(), 1, moments.as_slice());
        let mut out = self.positions(&m).column(0).into_owned();
        if let Some(offsets) = &self.point_offsets {
            // The model's misfit against the points, not the fit: the
            // loaded rod at fit + dc, the points at fit + offset.
            let projection = self.rigid.transpose() * offsets;
            out += offsets - &self.rigid * projection;
        }
        if let Some(prior) = &self.prior_rhs {
            // The misfit is W (A x - m) + R rho with rows L (rho - rho_port):
            // [W A; 0] x + [R; L] rho - [W m; L rho_port].
            let mut extra = DVector::zeros(self.rows);
            extra.rows_mut(self.rows - 5, 5).copy_from(prior);
            let projection = self.rigid.transpose() * &extra;
            out += extra - &self.rigid * projection;
        }
        out
    }
}
