//! A frame's estimate as the JSON outputs carry it (`estimate`'s lines and
//! the sessions' recorded frames): forces in N, moments in N*mm, positions
//! in mm (docs/formats.md).

use estimators::estimate::ForceEstimate;
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct ContactFields {
    s: f64,
    position: [f64; 3],
    force: [f64; 3],
}

/// Every field of a [`ForceEstimate`], vectors rounded to 1e-6.
#[derive(Debug, Serialize)]
pub struct EstimateFields {
    /// N
    pub insertion_force: f64,
    /// N, signed
    axial_force: f64,
    /// N
    base_force: [f64; 3],
    /// N*mm
    base_moment: [f64; 3],
    contacts: Vec<ContactFields>,
    /// N
    tip_force: [f64; 3],
    /// N
    friction: [f64; 3],
    /// RMS moment-balance misfit, N*mm
    residual: f64,
    /// N, 1 sigma
    pub uncertainty: Option<f64>,
}

fn v3(v: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [0, 1, 2].map(|k| (v[k] * 1e6).round() / 1e6)
}

impl From<&ForceEstimate> for EstimateFields {
    fn from(e: &ForceEstimate) -> EstimateFields {
        EstimateFields {
            insertion_force: e.insertion_force_n,
            axial_force: e.axial_force_n,
            base_force: v3(&e.base_force_n),
            base_moment: v3(&e.base_moment_nmm),
            contacts: e
                .contacts
                .iter()
                .map(|c| ContactFields {
                    s: c.s,
                    position: v3(&c.position_mm),
                    force: v3(&c.force_n),
                })
                .collect(),
            tip_force: v3(&e.tip_force_n),
            friction: v3(&e.friction_n),
            residual: e.residual_nmm,
            uncertainty: e.uncertainty_n,
        }
    }
}

/// A frame's estimate, or why there is none, as one JSON object:
/// `{"valid": true, ...}` or `{"valid": false, "reason"}`.
pub fn estimate_json(estimate: &Result<ForceEstimate, String>) -> String {
    match estimate {
        Ok(e) => {
            let mut object = serde_json::to_value(EstimateFields::from(e)).unwrap_or_default();
            object["valid"] = serde_json::Value::Bool(true);
            object.to_string()
        }
        Err(reason) => serde_json::json!({"valid": false, "reason": reason}).to_string(),
    }
}
