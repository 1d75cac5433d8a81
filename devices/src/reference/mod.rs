//! The reference force sensor (the ATI Mini40 under the phantom in the
//! thesis's validation): a Net F/T over its RDT UDP protocol ([`netft`],
//! with a simulated sensor), or a recorded CSV ([`csv`]). The simulated
//! rig's own Mini40 model is `rig::scenario::ReferenceSensor`.

pub mod csv;
pub mod netft;
