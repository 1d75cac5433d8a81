//! The vascular phantom: the rig's vessel tree (`estimators::vessels`), the
//! built-in one shaped like the thesis's, or a phantom file.

pub use estimators::vessels::{
    nearest_index, Capsule, PortSpec, RegistrationSpec, TargetSpec, VesselError as PhantomError,
    VesselSpec, VesselTree as Phantom, VesselTreeSpec as PhantomSpec, WallQuery,
};

/// The built-in phantom, shaped like the thesis's (see its `sources`).
pub const THESIS_AORTA: &str = "thesis-aorta";
const THESIS_AORTA_JSON: &str = include_str!("../../phantoms/thesis-aorta.json");

/// The built-in phantom by id, or a phantom file.
pub fn load(spec: &str) -> Result<Phantom, PhantomError> {
    if spec == THESIS_AORTA {
        return Phantom::from_json(THESIS_AORTA, THESIS_AORTA_JSON);
    }
    if spec.ends_with(".json") || std::path::Path::new(spec).exists() {
        let text = std::fs::read_to_string(spec).map_err(|e| PhantomError::Field {
            file: spec.into(),
            field: "(file)".into(),
            problem: e.to_string(),
        })?;
        return Phantom::from_json(spec, &text);
    }
    Err(PhantomError::Unknown {
        name: spec.into(),
        built_in: THESIS_AORTA.into(),
    })
}

/// The built-in phantom.
pub fn thesis() -> Phantom {
    Phantom::from_json(THESIS_AORTA, THESIS_AORTA_JSON).expect("built-in phantom is valid")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_phantom_is_connected_from_the_port_to_every_target() {
        let phantom = thesis();
        assert_eq!(phantom.spec.targets.len(), 3);
        // Walk each vessel's centerline: every sample is inside the lumen.
        for (v, line) in phantom.centerlines.iter().enumerate() {
            for p in line {
                let q = phantom.query(p, 1.07);
                assert!(
                    q.gap_mm < 0.0,
                    "vessel {v} centerline leaves the lumen at {p:?}"
                );
            }
            // Each branch's first point lies in another vessel too (joined lumens).
            if v > 0 {
                let others =
                    (0..phantom.capsules.len()).filter(|&k| phantom.capsules[k].vessel != v);
                assert!(
                    phantom.query_among(&line[0], 0.0, others).gap_mm < 0.0,
                    "vessel {v} is detached"
                );
            }
        }
        let target = &phantom.spec.targets["lsa"];
        let lsa = phantom.vessel_index(&target.vessel).unwrap();
        let end = *phantom.centerlines[lsa].last().unwrap();
        assert!(phantom.depth_in_vessel(lsa, &end).unwrap() > 40.0);
        assert!(phantom.depth_in_vessel(lsa, &phantom.port_mm).is_none());
    }

    #[test]
    fn bad_files_name_the_field_and_line() {
        let err = Phantom::from_json("p.json", "{\n \"name\": 3\n}").unwrap_err();
        assert!(err.to_string().starts_with("p.json:2:"), "{err}");
        let mut spec = thesis().spec;
        spec.vessels[2].points[1][3] = -1.0;
        let err = Phantom::from_spec("p.json", spec).unwrap_err().to_string();
        assert!(
            err.contains("vessels[2] (abdominal-aorta).points[1]"),
            "{err}"
        );
        assert!(load("nope").unwrap_err().to_string().contains(THESIS_AORTA));
    }
}
