//! The CathSense server: pipeline orchestration, websocket stream, REST API,
//! and the `cathsense` command line.
//!
//! - [`clock`]: wall-clock time for stamped records and messages.
//! - [`cli`]: the top level of the command line (clap) and its error exit.
//! - [`commands`]: one module per subcommand, its arguments and its run.
//! - [`args`]: argument parsers shared by several subcommands.
//! - [`pipeline`]: turns shape-sensor readings into [`protocol::Snapshot`]s,
//!   serialised once and published latest-only.
//! - [`actuation`]: the haptic devices and the interlock, subscribed to
//!   the pipeline's estimates.
//! - [`app`]: the axum router: static console, REST, `/api/v1/stream`.
//! - [`plots`]: SVG plots (plotters) for reports and runs; [`progress`]:
//!   progress of long work on stderr.
//! - [`plugins`]: the device plugins `serve` wires to the pipeline.
//! - [`simulators`]: the simulated rig's wristband and TorMag, from `sim`.
//! - [`inputs`]: catheters and input streams shared by the subcommands.
//! - [`igtl`]: OpenIGTLink for 3D Slicer (`serve --igtl`).
//! - [`http_client`]: a minimal HTTP/1.1 client for `bench soak` and the
//!   end-to-end tests.
//! - [`mcap_export`]: a recorded session as MCAP for Foxglove; [`foxglove`]:
//!   the live stream in the Foxglove WebSocket protocol.
//! - [`load`]: websocket and REST load on a running `serve` (`bench soak`,
//!   the end-to-end load tests).

pub mod actuation;
pub mod app;
pub mod args;
pub mod cli;
pub mod clock;
pub mod commands;
pub mod error;
pub mod estimate_fields;
pub mod foxglove;
pub mod http_client;
pub mod igtl;
pub mod inputs;
pub mod load;
pub mod mcap_export;
pub mod pipeline;
pub mod plots;
pub mod plugins;
pub mod progress;
pub mod recorder;
pub mod sessions_api;
pub mod simulators;
pub mod store;
