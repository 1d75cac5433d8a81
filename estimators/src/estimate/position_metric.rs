//! The balance's misfit in positions, where the points' noise is: the
//! metric that integrates a moment misfit into a centerline displacement,
//! the points' offsets from the reference, and the port's prior.

use super::moment_balance::{Balance, Station};
use crate::shape::PointResidual;
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Vector3};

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
/// fitted length, which the rod takes, is off by about as much; 2 read the
/// acceptance frames best.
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
