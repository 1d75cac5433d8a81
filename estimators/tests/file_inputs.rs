//! The catheter and vessel-model files, fuzzed: arbitrary text and single
//! corruptions of valid files never panic, and whatever is accepted is
//! physical. `PROPTEST_CASES=N` runs them longer.

use estimators::catheter::Catheter;
use estimators::synthetic::corrupted_text as corrupted;
use estimators::vessels::VesselTree;
use proptest::prelude::*;

/// The sample insertion's catheter, a valid catheter file.
const CATHETER: &str = include_str!("../../data/sample-insertion.catheter.json");

/// The rig's phantom, a valid vessel model.
const PHANTOM: &str = include_str!("../../devices/sim/phantoms/thesis-aorta.json");

proptest! {
    #[test]
    fn catheter_files(text in "\\PC{0,200}", at in any::<usize>(), with in any::<char>(), how in any::<u8>()) {
        let _ = Catheter::from_json("c", &text);
        prop_assert!(Catheter::from_json("c", CATHETER).is_ok());
        if let Ok(c) = Catheter::from_json("c", &corrupted(CATHETER, at, with, how)) {
            prop_assert!(c.length_mm > 0.0 && c.outer_diameter_mm > c.inner_diameter_mm.max(0.0));
            prop_assert!(c.bending_stiffness_nmm2().is_finite() && c.bending_stiffness_nmm2() > 0.0);
        }
    }

    #[test]
    fn vessel_files(text in "\\PC{0,200}", at in any::<usize>(), with in any::<char>(), how in any::<u8>()) {
        let _ = VesselTree::from_json("v", &text);
        prop_assert!(VesselTree::from_json("v", PHANTOM).is_ok());
        let _ = VesselTree::from_json("v", &corrupted(PHANTOM, at, with, how));
    }
}
