//! One module per `cathsense` subcommand, each owning its arguments and its
//! run.

pub mod bench;
pub mod bench_live;
pub mod bench_runs;
pub mod bench_soak;
pub mod calibrate;
pub mod catheter;
pub mod estimate;
pub mod fit;
pub mod metrics;
pub mod micarp;
pub mod reanalyze;
pub mod report;
pub mod serve;
pub mod simulate;
pub mod simulate_device;
pub mod token;
pub mod tormag;
pub mod triangulate;
