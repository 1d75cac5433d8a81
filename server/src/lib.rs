//! The CathSense server: pipeline orchestration, websocket stream, REST API.
//!
//! - [`cli`]: the `cathsense` command line (clap), one subcommand per stage.
//! - [`pipeline`]: turns shape-sensor readings into [`protocol::Snapshot`]s,
//!   serialised once and published latest-only.
//! - [`app`]: the axum router: static console, `/api/v1/health`,
//!   `/api/v1/stream`.
//! - [`serve`]: `cathsense serve`: loads inputs, starts plugins, runs the app.
//! - [`fit`]: `cathsense fit`: frames to fitted centerlines (JSON Lines).
//! - [`estimate`]: `cathsense estimate`: frames to force estimates.
//! - [`bench`]: `cathsense bench estimators`: accuracy and latency per method.
//! - [`inputs`]: catheters and input streams shared by the subcommands.
//! - [`stereo_cli`]: `cathsense calibrate` and `cathsense triangulate`.
//! - [`simulate`]: `cathsense simulate`: a scenario on the simulated rig, recorded.
//! - [`tormag`]: `cathsense tormag plan`.
//! - [`micarp`]: `cathsense micarp calibrate` and `cathsense micarp angles`.

pub mod app;
pub mod bench;
pub mod catheter_cli;
pub mod cli;
pub mod estimate;
pub mod fit;
pub mod inputs;
pub mod micarp;
pub mod pipeline;
pub mod serve;
pub mod simulate;
pub mod simulate_device;
pub mod stereo_cli;
pub mod tormag;
