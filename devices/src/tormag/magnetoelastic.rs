//! The MRE ring's magnetoelastic model (thesis Sec. 7.2.4-7.2.8), re-derived:
//! the design tool behind `cathsense tormag model`.
//!
//! The printed model cannot be evaluated as printed (docs/thesis.md): Gamma_1
//! carries a stray factor t (its terms have different units, so its value
//! depends on the unit system), Gamma_1 and Gamma_2 drop the 1/2 of Eq. 196,
//! Eq. 203 divides by lambda^2 where Eq. 202 has lambda, C10 and C01 swap
//! between Eq. 177 and Eq. 178-180, mu_d is never given, and Eq. 191 adds the
//! radial tractions of an axisymmetric ring as scalars: their vector sum over
//! the ring is zero whatever the stress, so it cannot fix lambda_1(R_i). This
//! module therefore does not reproduce Eq. 199/203; it solves the local radial
//! equilibrium the printed balance stands for.
//!
//! Model (ours):
//! - Field: b_R = a(s) / R (Eq. 152) with a(s) the power law through Table
//!   7.4 (a = 3120 (s/45)^-1.30 mT*mm, within 0.2 % of every tabulated
//!   value); b_Z = 0.37 (95 - s) + 1.22 mT (Eq. 156 as corrected in
//!   docs/thesis.md). b_Z is uniform, so it exerts no body force.
//! - Load: the magnetic body force of Eq. 192,
//!   f_R = -(mu_r - 1) / (mu_0 mu_r) a^2 / R^3, pulling the MRE toward the
//!   shaft.
//! - Material: incompressible, linearised about the reference state
//!   (Mooney-Rivlin with G0 = 2 (C10 + C01) gives sigma = -p I + 2 G0 eps to
//!   first order). The radial strain at the shaft reaches 14 % (MRE-10 at
//!   45 mm; 9 % for MRE-40), so the stresses there carry an error of that
//!   order, which the fitted mu_d absorbs; a finite-strain solution is the
//!   next refinement. The
//!   flat faces z = +-t/2 are traction free, so sigma_zz = 0 (the thesis's
//!   T_33 = 0, Eq. 184): the ring is in plane stress and thickens axially
//!   where it is compressed radially.
//! - Boundary conditions: u(R_o) = 0 (bonded to the holder), u(R_i) = 0
//!   (held by the shaft it presses on).
//! - Radial equilibrium d sigma_RR / dR + (sigma_RR - sigma_ThTh) / R + f_R = 0
//!   becomes 4 G0 d/dR ( (R u)' / R ) = -f_R, integrated in closed form:
//!   R u(R) = -A ln(R / R_i) + C (R^2 - R_i^2) / 2 with A = k / (8 G0),
//!   k = (mu_r - 1) a^2 / (mu_0 mu_r), C = 2 A ln(R_o / R_i) / (R_o^2 - R_i^2).
//! - Contact stress sigma_i = sigma_RR(R_i) = 4 G0 u'(R_i)
//!   = (k / 2) (2 ln(R_o/R_i) / (R_o^2 - R_i^2) - 1 / R_i^2) < 0: with
//!   displacement boundary conditions it does not depend on G0 (the
//!   displacements do, as 1/G0).
//! - Torque (Eq. 157): T_r = mu_d |sigma_i| 2 pi R_i^2 t lambda_3(R_i), with
//!   lambda_3(R_i) = 1 / (1 + u'(R_i)) from incompressibility (lambda_2 = 1
//!   at the shaft).
//!
//! Parameters: mu_d and mu_r are not separately identifiable from one MRE's
//! torques (they enter as a product), so mu_r follows the linear variation
//! with CIP volume fraction phi that the thesis cites ([335]), anchored at the
//! unfilled silicone: mu_r = 1 + c phi. mu_d and c are fitted to all eighteen
//! torques of Table 7.6 (columns in the corrected order, docs/thesis.md), weighted
//! by their standard deviations ([`fit_table_7_6`]). The displacements are
//! not fitted: Table 7.5's measured marker displacements check them.

use serde::Serialize;

/// mu_0, H/m.
pub const MU_0: f64 = 4.0e-7 * std::f64::consts::PI;

/// Table 7.2: MRE inner radius (the shaft's radius), mm.
pub const INNER_RADIUS_MM: f64 = 4.0;
/// Table 7.2: MRE outer radius (bonded to the holder), mm.
pub const OUTER_RADIUS_MM: f64 = 11.0;
/// Table 7.2: MRE thickness, mm.
pub const THICKNESS_MM: f64 = 20.0;
/// Roller diameter D_r, mm (T = D_r F / 2).
pub const ROLLER_DIAMETER_MM: f64 = 40.0;
/// The separations the field was simulated and the torque measured at, mm.
pub const TABLE_SEPARATIONS_MM: [f64; 6] = [45.0, 55.0, 65.0, 75.0, 85.0, 95.0];
/// Table 7.4: a(s), mT*mm, at [`TABLE_SEPARATIONS_MM`].
pub const TABLE_7_4_A_MTMM: [f64; 6] = [3120.0, 2403.0, 1935.0, 1606.0, 1365.0, 1181.0];

/// One of the three fabricated MREs (Table 7.3, Sec. 7.2.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Mre {
    #[serde(rename = "mre10")]
    Mre10,
    #[serde(rename = "mre20")]
    Mre20,
    #[serde(rename = "mre40")]
    Mre40,
}

impl Mre {
    pub const ALL: [Mre; 3] = [Mre::Mre10, Mre::Mre20, Mre::Mre40];

    pub fn parse(name: &str) -> Result<Mre, String> {
        match name.to_ascii_lowercase().replace('-', "").as_str() {
            "mre10" => Ok(Mre::Mre10),
            "mre20" => Ok(Mre::Mre20),
            "mre40" => Ok(Mre::Mre40),
            _ => Err(format!(
                "unknown MRE `{name}` (available: mre10, mre20, mre40)"
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Mre::Mre10 => "mre10",
            Mre::Mre20 => "mre20",
            Mre::Mre40 => "mre40",
        }
    }

    /// CIP volume fraction (Table 7.3).
    pub fn cip_fraction(self) -> f64 {
        match self {
            Mre::Mre10 => 0.10,
            Mre::Mre20 => 0.20,
            Mre::Mre40 => 0.40,
        }
    }

    /// Initial shear modulus G0, Pa (Sec. 7.2.2).
    pub fn shear_modulus_pa(self) -> f64 {
        match self {
            Mre::Mre10 => 81.0e3,
            Mre::Mre20 => 183.0e3,
            Mre::Mre40 => 281.0e3,
        }
    }

    /// Table 7.6: measured resistant torque (mean, SD), mNm, at
    /// [`TABLE_SEPARATIONS_MM`] (the printed columns reversed, docs/thesis.md).
    pub fn table_7_6_mnm(self) -> [(f64, f64); 6] {
        match self {
            Mre::Mre10 => [
                (54.2, 1.2),
                (32.3, 0.7),
                (19.8, 0.7),
                (13.4, 0.8),
                (7.7, 0.6),
                (2.8, 0.8),
            ],
            Mre::Mre20 => [
                (80.4, 1.3),
                (47.8, 0.8),
                (29.5, 0.9),
                (19.9, 0.9),
                (11.7, 0.8),
                (4.2, 0.7),
            ],
            Mre::Mre40 => [
                (115.5, 0.7),
                (68.6, 1.0),
                (42.2, 0.5),
                (28.6, 0.4),
                (17.0, 0.6),
                (5.9, 0.5),
            ],
        }
    }

    /// Table 7.5: measured radial displacement of the four markers at
    /// s = 45 mm (the first two near R = 6 mm, the last two near 9 mm), mm.
    pub fn table_7_5_measured_mm(self) -> [f64; 4] {
        match self {
            Mre::Mre10 => [-0.11, -0.12, -0.03, -0.03],
            Mre::Mre20 => [-0.09, -0.10, -0.02, -0.02],
            Mre::Mre40 => [-0.05, -0.05, -0.01, -0.02],
        }
    }
}

/// Marker radii of Table 7.5 ("approximately at R = 6 mm and R = 9 mm").
pub const TABLE_7_5_MARKER_RADII_MM: [f64; 4] = [6.0, 6.0, 9.0, 9.0];

/// Fitted friction and permeability law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Parameters {
    /// Dynamic friction coefficient MRE-iron.
    pub mu_d: f64,
    /// mu_r = 1 + c phi.
    pub permeability_slope: f64,
}

impl Parameters {
    pub fn relative_permeability(&self, mre: Mre) -> f64 {
        1.0 + self.permeability_slope * mre.cip_fraction()
    }
}

/// a(s) of Eq. 152: the power law a0 (s / 45)^-n fitted in log-log space to
/// Table 7.4. Returns (a0 mT*mm, n).
pub fn field_law() -> (f64, f64) {
    let xs: Vec<f64> = TABLE_SEPARATIONS_MM
        .iter()
        .map(|s| (s / 45.0).ln())
        .collect();
    let ys: Vec<f64> = TABLE_7_4_A_MTMM.iter().map(|a| a.ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    let slope = sxy / sxx;
    ((my - slope * mx).exp(), -slope)
}

/// a(s), mT*mm.
pub fn field_a_mtmm(separation_mm: f64) -> f64 {
    let (a0, n) = field_law();
    a0 * (separation_mm / 45.0).powf(-n)
}

/// b_Z(s), mT (Eq. 156 corrected: 19.5 mT at 45 mm, 1.22 mT at 95 mm).
pub fn field_z_mt(separation_mm: f64) -> f64 {
    0.37 * (95.0 - separation_mm) + 1.22
}

/// The ring's state at one separation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RingState {
    pub mre: Mre,
    pub separation_mm: f64,
    pub mu_r: f64,
    pub mu_d: f64,
    #[serde(rename = "g0_kPa")]
    pub g0_kpa: f64,
    /// b_R at the shaft and at the holder, mT.
    #[serde(rename = "b_r_inner_mT")]
    pub b_r_inner_mt: f64,
    #[serde(rename = "b_r_outer_mT")]
    pub b_r_outer_mt: f64,
    #[serde(rename = "b_z_mT")]
    pub b_z_mt: f64,
    /// Cauchy radial stress at the shaft (negative: compressive), kPa.
    #[serde(rename = "contact_stress_kPa")]
    pub contact_stress_kpa: f64,
    /// Radial stretch at the shaft, lambda_1(R_i) = 1 + u'(R_i).
    pub radial_stretch_inner: f64,
    /// Resistant torque T_r, mNm.
    #[serde(rename = "torque_mNm")]
    pub torque_mnm: f64,
    /// The force it renders on the catheter through the roller, N.
    pub force_n: f64,
    /// Radial displacement u at 6 and 9 mm (the markers of Table 7.5), mm.
    pub displacement_6mm_mm: f64,
    pub displacement_9mm_mm: f64,
}

/// The closed-form plane-stress solution for one MRE, field and parameters.
#[derive(Debug, Clone, Copy)]
pub struct Ring {
    /// A = k / (8 G0), m^2.
    a_m2: f64,
    /// C, dimensionless.
    c: f64,
    g0_pa: f64,
    ri_m: f64,
}

impl Ring {
    /// `a_mtmm` is a(s) of Eq. 152.
    pub fn new(mre: Mre, mu_r: f64, a_mtmm: f64) -> Ring {
        let ri = INNER_RADIUS_MM * 1e-3;
        let ro = OUTER_RADIUS_MM * 1e-3;
        let a_tm = a_mtmm * 1e-6;
        let k = (mu_r - 1.0) / (MU_0 * mu_r) * a_tm * a_tm; // Pa * m^2
        let g0 = mre.shear_modulus_pa();
        let a = k / (8.0 * g0);
        let c = 2.0 * a * (ro / ri).ln() / (ro * ro - ri * ri);
        Ring {
            a_m2: a,
            c,
            g0_pa: g0,
            ri_m: ri,
        }
    }

    /// Body force f_R(R) of Eq. 192, N/m^3 (R in m).
    pub fn body_force_n_m3(&self, r_m: f64) -> f64 {
        -8.0 * self.g0_pa * self.a_m2 / (r_m * r_m * r_m)
    }

    /// Radial displacement u(R), m.
    pub fn displacement_m(&self, r_m: f64) -> f64 {
        (-self.a_m2 * (r_m / self.ri_m).ln() + self.c * (r_m * r_m - self.ri_m * self.ri_m) / 2.0)
            / r_m
    }

    /// u'(R).
    pub fn displacement_gradient(&self, r_m: f64) -> f64 {
        (-self.a_m2 / r_m + self.c * r_m - self.displacement_m(r_m)) / r_m
    }

    /// (sigma_RR, sigma_ThTh), Pa, in plane stress with sigma_zz = 0:
    /// sigma_RR = 2 G0 (2 u' + u/R), sigma_ThTh = 2 G0 (u' + 2 u/R).
    pub fn stress_pa(&self, r_m: f64) -> (f64, f64) {
        let (u, du) = (self.displacement_m(r_m), self.displacement_gradient(r_m));
        (
            2.0 * self.g0_pa * (2.0 * du + u / r_m),
            2.0 * self.g0_pa * (du + 2.0 * u / r_m),
        )
    }
}

/// The ring at `separation_mm` (45-95 mm, the range Table 7.4 covers).
pub fn ring_state(mre: Mre, separation_mm: f64, params: &Parameters) -> Result<RingState, String> {
    let (lo, hi) = (TABLE_SEPARATIONS_MM[0], TABLE_SEPARATIONS_MM[5]);
    if !separation_mm.is_finite() || !(lo..=hi).contains(&separation_mm) {
        return Err(format!(
            "--separation must be within the simulated field's range {lo}-{hi} mm, got {separation_mm}"
        ));
    }
    let mu_r = params.relative_permeability(mre);
    let a = field_a_mtmm(separation_mm);
    let ring = Ring::new(mre, mu_r, a);
    let ri = ring.ri_m;
    let (sigma_i, _) = ring.stress_pa(ri);
    let stretch = 1.0 + ring.displacement_gradient(ri);
    let t = THICKNESS_MM * 1e-3;
    let torque_nm =
        params.mu_d * sigma_i.abs() * 2.0 * std::f64::consts::PI * ri * ri * t / stretch;
    let torque_mnm = torque_nm * 1e3;
    Ok(RingState {
        mre,
        separation_mm,
        mu_r,
        mu_d: params.mu_d,
        g0_kpa: mre.shear_modulus_pa() / 1e3,
        b_r_inner_mt: a / INNER_RADIUS_MM,
        b_r_outer_mt: a / OUTER_RADIUS_MM,
        b_z_mt: field_z_mt(separation_mm),
        contact_stress_kpa: sigma_i / 1e3,
        radial_stretch_inner: stretch,
        torque_mnm,
        force_n: 2.0 * torque_mnm / ROLLER_DIAMETER_MM,
        displacement_6mm_mm: ring.displacement_m(6e-3) * 1e3,
        displacement_9mm_mm: ring.displacement_m(9e-3) * 1e3,
    })
}

/// The fit of [`Parameters`] to Table 7.6.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableFit {
    pub parameters: Parameters,
    /// Weighted residual sum of squares (chi^2, 18 points, 2 parameters).
    pub chi_squared: f64,
    /// RMS of model minus measured torque, mNm.
    pub rms_mnm: f64,
    /// Per MRE, per separation: (measured mean, model), mNm.
    pub points: Vec<(Mre, f64, f64, f64)>,
}

fn chi_squared_at(slope: f64) -> (f64, f64) {
    // For a given permeability law the torque is linear in mu_d: weighted
    // least squares in closed form.
    let unit = |mre: Mre, s: f64| {
        let p = Parameters {
            mu_d: 1.0,
            permeability_slope: slope,
        };
        ring_state(mre, s, &p)
            .map(|r| r.torque_mnm)
            .unwrap_or(f64::NAN)
    };
    let (mut num, mut den) = (0.0, 0.0);
    for mre in Mre::ALL {
        for (s, (mean, sd)) in TABLE_SEPARATIONS_MM.iter().zip(mre.table_7_6_mnm()) {
            let g = unit(mre, *s);
            num += g * mean / (sd * sd);
            den += g * g / (sd * sd);
        }
    }
    let mu_d = num / den;
    let mut chi = 0.0;
    for mre in Mre::ALL {
        for (s, (mean, sd)) in TABLE_SEPARATIONS_MM.iter().zip(mre.table_7_6_mnm()) {
            let r = (mu_d * unit(mre, *s) - mean) / sd;
            chi += r * r;
        }
    }
    (chi, mu_d)
}

/// Fits mu_d and c (mu_r = 1 + c phi) to Table 7.6: golden-section search
/// over c in [0.1, 100] (mu_r of MRE-40 from 1.04 to 41), mu_d in closed
/// form at each c.
pub fn fit_table_7_6() -> TableFit {
    let (mut lo, mut hi) = (0.1f64.ln(), 100f64.ln());
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let f = |x: f64| chi_squared_at(x.exp()).0;
    let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    while hi - lo > 1e-9 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = f(x2);
        }
    }
    let slope = ((lo + hi) / 2.0).exp();
    let (chi, mu_d) = chi_squared_at(slope);
    let parameters = Parameters {
        mu_d,
        permeability_slope: slope,
    };
    let mut points = Vec::new();
    let mut sq = 0.0;
    for mre in Mre::ALL {
        for (s, (mean, _)) in TABLE_SEPARATIONS_MM.iter().zip(mre.table_7_6_mnm()) {
            let model = ring_state(mre, *s, &parameters)
                .expect("table separation")
                .torque_mnm;
            sq += (model - mean).powi(2);
            points.push((mre, *s, mean, model));
        }
    }
    let rms_mnm = (sq / points.len() as f64).sqrt();
    TableFit {
        parameters,
        chi_squared: chi,
        rms_mnm,
        points,
    }
}

#[cfg(test)]
mod tests;
