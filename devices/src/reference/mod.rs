//! The reference force sensor (the ATI Mini40 under the phantom in the
//! thesis's validation): a Net F/T over its RDT UDP protocol ([`netft`]),
//! or a recorded CSV ([`csv`]). Their simulators are in the `sim` crate.

pub mod csv;
pub mod netft;
