//! Catheter library: the file contract of docs/formats.md and built-in catheters.
//!
//! A catheter file is JSON: `{"length", "outer_diameter", "inner_diameter"`
//! (mm)`, "youngs_modulus"` (MPa = N/mm^2)`, "poisson", "density"` (kg/mm^3)`}`.
//! Section properties follow thesis Tables 3.2 / 4.3 with the corrections of
//! docs/thesis.md: I = pi/64 (OD^4 - ID^4), A = pi/4 (OD^2 - ID^2) (the table's
//! "A = 2.14" is the outer diameter).

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Geometry and material of a catheter (units in the field names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Catheter {
    /// Id in the library, or the file it came from.
    pub id: String,
    /// Working length, mm.
    pub length_mm: f64,
    pub outer_diameter_mm: f64,
    pub inner_diameter_mm: f64,
    /// Young's modulus E, MPa (N/mm^2).
    pub youngs_modulus_mpa: f64,
    /// Poisson's ratio (dimensionless).
    pub poisson: f64,
    /// Density, kg/mm^3.
    pub density_kg_per_mm3: f64,
    /// Relative (1-sigma) uncertainty of E, hence of EI and of every force
    /// estimated from curvature.
    pub stiffness_rel_uncertainty: f64,
}

/// A pre-shaped distal curve of uniform rest curvature (a guide catheter's
/// tip): its bending plane turns with the catheter, so an estimator knows
/// its size, not its direction.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TipCurve {
    /// Length of the curved distal part, mm.
    pub length_mm: f64,
    /// Total bend angle of that part, deg.
    pub angle_deg: f64,
}

impl TipCurve {
    /// Rest turning angle between material distances `a` and `b` from the
    /// tip, rad.
    pub fn turning_rad(&self, a: f64, b: f64) -> f64 {
        let overlap = (b.min(self.length_mm) - a.max(0.0)).max(0.0);
        self.angle_deg.to_radians() / self.length_mm * overlap
    }

    /// Rest curvature of the curved part, 1/mm.
    pub fn curvature_per_mm(&self) -> f64 {
        self.angle_deg.to_radians() / self.length_mm
    }
}

/// A catheter file or built-in definition that does not make sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CatheterError {
    #[error("catheter JSON is malformed: {0}")]
    Json(String),
    #[error("field `{field}`: {problem}")]
    Field {
        field: &'static str,
        problem: String,
    },
    #[error("unknown catheter id `{0}` (built-in: {list})", list = builtin_ids().join(", "))]
    UnknownId(String),
}

/// The file contract of docs/formats.md, field names as written there.
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct CatheterFile {
    length: f64,
    outer_diameter: f64,
    inner_diameter: f64,
    youngs_modulus: f64,
    poisson: f64,
    density: f64,
    /// Optional: relative 1-sigma uncertainty of E; absent means unknown (0).
    #[serde(default)]
    stiffness_rel_uncertainty: f64,
}

/// RunWay 6Fr guide catheter (thesis Tables 3.2 / 4.3, docs/thesis.md): E chosen so
/// that EI equals the measured 3-point-bending value k s^3 / 48 = 715.7 N*mm^2
/// (k = 0.0671 +- 0.0023 N/mm, s = 80 mm, i.e. +-3.4 %).
pub const RUNWAY_6FR: &str = "runway-6fr";

/// Ids of the built-in catheters.
pub fn builtin_ids() -> Vec<&'static str> {
    vec![RUNWAY_6FR]
}

impl Catheter {
    /// A built-in catheter by id.
    pub fn builtin(id: &str) -> Result<Catheter, CatheterError> {
        match id {
            RUNWAY_6FR => {
                let od: f64 = 2.14;
                let id_mm: f64 = 1.85;
                let ei_measured = 0.0671 * 80f64.powi(3) / 48.0;
                let i = PI / 64.0 * (od.powi(4) - id_mm.powi(4));
                Catheter {
                    id: RUNWAY_6FR.into(),
                    length_mm: 1000.0,
                    outer_diameter_mm: od,
                    inner_diameter_mm: id_mm,
                    youngs_modulus_mpa: ei_measured / i,
                    poisson: 0.395,
                    density_kg_per_mm3: 1.1e-6,
                    stiffness_rel_uncertainty: 0.0023 / 0.0671,
                }
                .validated()
            }
            other => Err(CatheterError::UnknownId(other.to_string())),
        }
    }

    /// Parses a catheter file (docs/formats.md contract); `id` names it in messages.
    pub fn from_json(id: &str, text: &str) -> Result<Catheter, CatheterError> {
        let file: CatheterFile =
            serde_json::from_str(text).map_err(|e| CatheterError::Json(e.to_string()))?;
        Catheter {
            id: id.to_string(),
            length_mm: file.length,
            outer_diameter_mm: file.outer_diameter,
            inner_diameter_mm: file.inner_diameter,
            youngs_modulus_mpa: file.youngs_modulus,
            poisson: file.poisson,
            density_kg_per_mm3: file.density,
            stiffness_rel_uncertainty: file.stiffness_rel_uncertainty,
        }
        .validated()
    }

    /// The catheter as a file of the docs/formats.md contract (pretty JSON).
    pub fn to_file_json(&self) -> String {
        let file = CatheterFile {
            length: self.length_mm,
            outer_diameter: self.outer_diameter_mm,
            inner_diameter: self.inner_diameter_mm,
            youngs_modulus: self.youngs_modulus_mpa,
            poisson: self.poisson,
            density: self.density_kg_per_mm3,
            stiffness_rel_uncertainty: self.stiffness_rel_uncertainty,
        };
        serde_json::to_string_pretty(&file).expect("finite numbers") + "\n"
    }

    /// This catheter with a measured bending stiffness: E = EI / I.
    pub fn with_measured_stiffness(
        &self,
        id: &str,
        ei_nmm2: f64,
        rel_uncertainty: f64,
    ) -> Result<Catheter, CatheterError> {
        Catheter {
            id: id.to_string(),
            youngs_modulus_mpa: ei_nmm2 / self.second_moment_mm4(),
            stiffness_rel_uncertainty: rel_uncertainty,
            ..self.clone()
        }
        .validated()
    }

    fn validated(self) -> Result<Catheter, CatheterError> {
        let positive = [
            ("length", self.length_mm),
            ("outer_diameter", self.outer_diameter_mm),
            ("youngs_modulus", self.youngs_modulus_mpa),
            ("density", self.density_kg_per_mm3),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(CatheterError::Field {
                    field,
                    problem: format!("must be a positive finite number, got {value}"),
                });
            }
        }
        if !(self.inner_diameter_mm >= 0.0 && self.inner_diameter_mm < self.outer_diameter_mm) {
            return Err(CatheterError::Field {
                field: "inner_diameter",
                problem: format!(
                    "must be in [0, outer_diameter = {} mm), got {} mm",
                    self.outer_diameter_mm, self.inner_diameter_mm
                ),
            });
        }
        if !(self.poisson > -1.0 && self.poisson < 0.5) {
            return Err(CatheterError::Field {
                field: "poisson",
                problem: format!("must be in (-1, 0.5), got {}", self.poisson),
            });
        }
        if !(self.stiffness_rel_uncertainty >= 0.0 && self.stiffness_rel_uncertainty < 1.0) {
            return Err(CatheterError::Field {
                field: "stiffness_rel_uncertainty",
                problem: format!("must be in [0, 1), got {}", self.stiffness_rel_uncertainty),
            });
        }
        Ok(self)
    }

    /// Second moment of area of the tube, I = pi/64 (OD^4 - ID^4), mm^4.
    pub fn second_moment_mm4(&self) -> f64 {
        PI / 64.0 * (self.outer_diameter_mm.powi(4) - self.inner_diameter_mm.powi(4))
    }

    /// Cross-section area A = pi/4 (OD^2 - ID^2), mm^2.
    pub fn area_mm2(&self) -> f64 {
        PI / 4.0 * (self.outer_diameter_mm.powi(2) - self.inner_diameter_mm.powi(2))
    }

    /// Bending stiffness EI, N*mm^2.
    pub fn bending_stiffness_nmm2(&self) -> f64 {
        self.youngs_modulus_mpa * self.second_moment_mm4()
    }

    /// Torsional stiffness GJ = E / (2 (1 + nu)) * 2 I, N*mm^2.
    pub fn torsional_stiffness_nmm2(&self) -> f64 {
        self.youngs_modulus_mpa / (2.0 * (1.0 + self.poisson)) * 2.0 * self.second_moment_mm4()
    }

    /// Mass per unit length rho A, kg/mm.
    pub fn linear_density_kg_per_mm(&self) -> f64 {
        self.density_kg_per_mm3 * self.area_mm2()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn runway_section_properties_match_the_corrected_tables() {
        let c = Catheter::builtin(RUNWAY_6FR).unwrap();
        // docs/thesis.md: I = 0.455 mm^4, A = 0.909 mm^2, EI measured 715.7 N*mm^2 +- 3.4 %.
        assert!(
            rel(c.second_moment_mm4(), 0.455) < 2e-3,
            "{}",
            c.second_moment_mm4()
        );
        assert!(rel(c.area_mm2(), 0.909) < 2e-3, "{}", c.area_mm2());
        assert!(rel(c.bending_stiffness_nmm2(), 715.7) < 1e-3);
        assert!(rel(c.stiffness_rel_uncertainty, 0.034) < 0.01);
    }

    #[test]
    fn torsion_ratio_matches_the_sample_data_generator() {
        // data/README.md: GJ = EI / 1.395, i.e. EI/GJ = 1 + nu.
        let c = Catheter::builtin(RUNWAY_6FR).unwrap();
        let ratio = c.bending_stiffness_nmm2() / c.torsional_stiffness_nmm2();
        assert!((ratio - 1.395).abs() < 1e-12, "{ratio}");
    }

    #[test]
    fn sample_catheter_file_parses_to_the_measured_stiffness() {
        let text = include_str!("../../data/sample-insertion.catheter.json");
        let c = Catheter::from_json("sample", text).unwrap();
        assert!(
            rel(c.bending_stiffness_nmm2(), 715.7) < 1e-3,
            "{}",
            c.bending_stiffness_nmm2()
        );
        assert_eq!(c.length_mm, 80.0);
    }

    #[test]
    fn a_measured_stiffness_round_trips_through_the_file_contract() {
        let c = Catheter::builtin(RUNWAY_6FR)
            .unwrap()
            .with_measured_stiffness("bench", 690.0, 0.02)
            .unwrap();
        assert!(rel(c.bending_stiffness_nmm2(), 690.0) < 1e-12);
        let back = Catheter::from_json("bench", &c.to_file_json()).unwrap();
        assert_eq!(back, c);
        assert!(Catheter::builtin(RUNWAY_6FR)
            .unwrap()
            .with_measured_stiffness("bad", 690.0, 1.5)
            .is_err());
    }

    #[test]
    fn bad_fields_are_named() {
        let text = r#"{"length": 80, "outer_diameter": 2.0, "inner_diameter": 2.5,
                        "youngs_modulus": 1500, "poisson": 0.4, "density": 1e-6}"#;
        let err = Catheter::from_json("x", text).unwrap_err();
        assert!(err.to_string().contains("inner_diameter"), "{err}");
        let text = r#"{"length": -1, "outer_diameter": 2.0, "inner_diameter": 1.5,
                        "youngs_modulus": 1500, "poisson": 0.4, "density": 1e-6}"#;
        assert!(Catheter::from_json("x", text)
            .unwrap_err()
            .to_string()
            .contains("`length`"));
        let missing = r#"{"length": 80}"#;
        assert!(Catheter::from_json("x", missing)
            .unwrap_err()
            .to_string()
            .contains("outer_diameter"));
        assert!(matches!(
            Catheter::builtin("nope"),
            Err(CatheterError::UnknownId(_))
        ));
    }
}
