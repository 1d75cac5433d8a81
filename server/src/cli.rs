//! The `cathsense` command line.

use crate::commands;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// CathSense: catheter shape and contact force from images, rendered as
/// haptic feedback for robot-assisted cardiovascular intervention.
///
/// Every stage is a subcommand that works on files (JSON Lines in, JSON Lines
/// out), so a lab can script it; `serve` runs them live behind the console.
#[derive(Debug, Parser)]
#[command(name = "cathsense", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

// Parsed once per run: the size of the largest variant (serve's many
// devices) costs nothing, and boxing it would only add indirection.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the live pipeline and the console at http://ADDR/.
    ///
    /// Serves the console from --static-dir, the health endpoint at
    /// /api/v1/health and the snapshot websocket at /api/v1/stream. The shape
    /// source replays a recorded frames file (JSON Lines, docs/formats.md) at its
    /// own timestamps, looping, with a ground-truth file beside it replayed as
    /// the reference force sensor; or, with --stereo, segments and
    /// triangulates live stereo images.
    Serve(commands::serve::ServeArgs),
    /// Fit the catheter centerline of every frame (JSON Lines in, JSON Lines out).
    ///
    /// One output line per frame: t, model ("bezier" or "composite"), degree,
    /// control_points (mm), length (mm), length_error (fraction of the
    /// inserted length, if the frame has one), residual_rms (mm), noise (mm),
    /// and samples at evenly spaced normalised arc length s in [0, 1] with
    /// position (mm), tangent, curvature (1/mm), kappa_g and kappa_n (1/mm,
    /// components in the rotation-minimising frame). A frame that cannot be
    /// fitted gives {"t", "valid": false, "reason"}; malformed input stops
    /// with an error naming the line and field.
    Fit(commands::fit::FitArgs),
    /// Estimate contact and insertion forces of every frame (JSON Lines).
    ///
    /// Fits each frame's centerline, then runs the force estimator. One line
    /// per frame: t, method, insertion_force (N, |base_force|), axial_force
    /// (N, signed, positive when the vessel resists insertion), base_force
    /// (N, force of the port on the catheter), base_moment (N*mm), contacts
    /// [{s, position mm, force N on the catheter}], tip_force (N), friction
    /// (N), residual (N*mm), uncertainty (N, 1 sigma), elapsed_ms. A frame
    /// that cannot be estimated gives {"t", "valid": false, "reason"}.
    Estimate(commands::estimate::EstimateArgs),
    /// Benchmark a stage: accuracy against ground truth and latency per frame.
    ///
    /// `bench estimators`: every built estimator on frames made by the forward
    /// rod (1-3 contacts, stereo noise), on the sample insertion's recorded
    /// truth and on Table 5.1's steerable sections; prints MAE and max error
    /// (N), loci found within 5 % of the length, median and p95 latency (ms).
    /// Run the release build for meaningful times.
    Bench(commands::bench::BenchArgs),
    /// Run a scenario on the simulated rig and record it.
    ///
    /// A scripted operator cannulates the target (lsa: left subclavian, bca:
    /// brachiocephalic, aa: ascending aorta) from the femoral access of the
    /// built-in phantom with a pre-curved RunWay 6Fr; the catheter is a
    /// quasi-static discrete rod with wall contact and stick-slip friction.
    /// Writes to --out: frames.jsonl (points from the real stereo pipeline
    /// on the rendered images), truth.jsonl (per frame: insertion_force N,
    /// base_force N, axial_force N, base_moment N*mm, phantom_force N,
    /// contacts [{s, position mm, force N, friction N, length_mm,
    /// slipping}], robot {insertion_mm, rotation_deg}), reference.jsonl (the
    /// simulated ATI Mini40 under the phantom, N), images/ with --images,
    /// run.json (phantom with its port pose and sources, catheter, cameras, seed, timings, the
    /// drawn registration error), vessels.json (the vessel model a lab would have: the phantom as
    /// registered with that error, in the phantom's format) and force_trace.svg. Deterministic
    /// for a given seed.
    Simulate(commands::simulate::SimulateArgs),
    /// TorMag haptic brake tools (thesis Ch. 7).
    ///
    /// `tormag plan --force N`: the roller torque (mNm) for a desired force on
    /// the catheter, the magnet separation (mm) that renders it on the MRE's
    /// calibration curve (Eq. 204), and whether the device can render it;
    /// printed as one JSON object {force_n, torque_mNm, separation_mm,
    /// feasible, rendered_force_n, reason?}.
    Tormag(commands::tormag::TormagArgs),
    /// Catheter library tools: `catheter identify` measures EI from a bench
    /// test (three-point bending or cantilever force-displacement CSV) with
    /// its uncertainty and can save the catheter into the library;
    /// `catheter list` shows the library.
    Catheter(commands::catheter::CatheterArgs),
    /// Run a simulated device on a fresh pseudo-terminal, for bench tests of
    /// `serve --robot/--tormag/--dc-motor` without hardware.
    ///
    /// Prints `simulated DEVICE on /dev/pts/N` on stdout, then serves the
    /// device's protocol until Ctrl-C: robot (CSR1: PID axes, encoders,
    /// limits, e-stop), tormag (TMG1: the identified drive under the
    /// separation PID, torque sensor on the Eq. 204 curve), dc-motor (DCM1:
    /// the 1 kHz current loop on the simulated motor, 300 ms watchdog).
    SimulateDevice(commands::simulate_device::SimulateDeviceArgs),
    /// MiCarp wrist rotation sensor tools (thesis Ch. 6).
    ///
    /// `micarp calibrate`: relative rotation of the two IMU boards (Kabsch,
    /// orthonormal by construction), accelerometer offsets, gyro biases, the
    /// catheter axis and the grasp threshold from a recording. `micarp
    /// angles`: per sample {t, angle_deg, grasp, increment_deg, valid}, the
    /// signed, unwrapped rotation about the catheter axis. Input lines:
    /// {"t" s, "a1" [g], "a2" [g], "w1" [rad/s]?, "w2" [rad/s]?, "pressure_v" V}.
    Micarp(commands::micarp::MicarpArgs),
    /// Calibrate a stereo camera pair from checkerboard image pairs.
    ///
    /// Finds the board's inner corners in each pair (sub-pixel), calibrates
    /// each camera and the pair (OpenCV pinhole model with distortion) and
    /// fits the thesis's linear 3x5 mapping Psi to the same corners. Reports
    /// per-axis RMS (mm) and R^2 on stderr and as JSON on stdout; the world
    /// frame is the board of the first usable pair.
    Calibrate(commands::calibrate::CalibrateArgs),
    /// Triangulate the catheter's centerline from one stereo image pair.
    ///
    /// Segments the catheter in each image against its reference (the same
    /// camera's image without the catheter), orders it from the port to the
    /// tip, pairs the two views and triangulates. Prints one frames line
    /// {"t", "points": [[x,y,z] mm, port first]} that `fit` reads.
    Triangulate(commands::triangulate::TriangulateArgs),
    /// Procedure metrics of a force series (thesis Sec. 3.3.3, 4.3.4).
    ///
    /// `metrics --input E.jsonl [--reference R.jsonl]`: mean (N), max (N),
    /// fit (force impact over time, N*s), peaks (major peaks: at least 0.1 N
    /// high, risen and fallen by 0.1 N), f_min (minimum detectable force: the
    /// smallest estimate within 5 % of a reference above 0.1 N, N) and mae (N)
    /// against the reference aligned by timestamp, and `ma10` with the same
    /// for the 10-sample trailing moving average; JSON, or `--format table`.
    /// `metrics compare --estimate E1 E2 ... --reference R1 R2 ...`: each
    /// metric's mean and SD across the repetitions for estimate and
    /// reference, and the Wilcoxon signed-rank test between them
    /// (`wilcoxon: {statistic, p}`; exact below 50 untied pairs).
    Metrics(commands::metrics::MetricsArgs),
    /// The REST API's access tokens (kept as SHA-256 hashes in the store).
    ///
    /// `token add --role operator|observer --name NAME` prints a new token
    /// once; `token list` shows names, roles and creation times; `token
    /// revoke NAME`. Requests carry `Authorization: Bearer TOKEN` (the
    /// websocket: `?token=TOKEN`). Once a token exists every API request
    /// needs one; observers read and change nothing (403). With none, `serve`
    /// accepts only loopback clients and refuses a non-loopback --addr.
    Token(commands::token::TokenArgs),
    /// Re-estimate recorded sessions with another method or catheter, as the
    /// live pipeline would have, from what each recorded (points, catheter,
    /// tip curve, friction, vessel model); each result is stored beside the
    /// original. `--session ID` (repeatable) or `--all`; sessions run in
    /// parallel; running it again finishes an interrupted run.
    Reanalyze(commands::reanalyze::ReanalyzeArgs),
    /// A procedure as a page to keep: `--session ID` (from the store) or
    /// `--run DIR` (a `simulate` run, estimated) to DIR/index.html with the
    /// procedure metrics as the thesis's Table 4.4, the force over time and
    /// the rendered force's phase portrait against what TorMag renders.
    Report(commands::report::ReportArgs),
}

/// Parses the command line and runs the subcommand. Every failure is one
/// line on stderr and a non-zero exit: 2 for a bad command line, 1 for a bad
/// input or a runtime fault.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(e),
    };
    init_tracing();
    let result = match cli.command {
        Command::Serve(args) => commands::serve::run(args),
        Command::Fit(args) => commands::fit::run(args),
        Command::Estimate(args) => commands::estimate::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Simulate(args) => commands::simulate::run(args),
        Command::Tormag(args) => commands::tormag::run(args),
        Command::SimulateDevice(args) => commands::simulate_device::run(args),
        Command::Catheter(args) => commands::catheter::run(args),
        Command::Micarp(args) => commands::micarp::run(args),
        Command::Calibrate(args) => commands::calibrate::run(args),
        Command::Triangulate(args) => commands::triangulate::run(args),
        Command::Metrics(args) => commands::metrics::run(args),
        Command::Token(args) => commands::token::run(args),
        Command::Reanalyze(args) => commands::reanalyze::run(args),
        Command::Report(args) => commands::report::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("cathsense: error: {message}");
            ExitCode::FAILURE
        }
    }
}

/// `--help` and `--version` print as usual; any other clap error is folded to
/// one line that names the problem and where to read more.
fn usage_error(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp
        | ErrorKind::DisplayVersion
        | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = e.print();
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            }
        }
        _ => {
            let rendered = e.render().to_string();
            let first = rendered.lines().next().unwrap_or("invalid command line");
            let first = first.strip_prefix("error: ").unwrap_or(first);
            // A closed set's choices follow on a line of their own: keep them.
            let choices = rendered
                .lines()
                .map(str::trim)
                .find(|l| l.starts_with("[possible values:"))
                .map(|l| format!(" {l}"))
                .unwrap_or_default();
            eprintln!("cathsense: error: {first}{choices} (see 'cathsense --help')");
            ExitCode::from(2)
        }
    }
}

fn init_tracing() {
    use tracing_subscriber::EnvFilter;
    let filter =
        EnvFilter::try_from_env("CATHSENSE_LOG").unwrap_or_else(|_| EnvFilter::new("info"));
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn serve_defaults_to_the_simulated_rig() {
        let cli = Cli::try_parse_from(["cathsense", "serve"]).unwrap();
        let Command::Serve(args) = cli.command else {
            panic!("parsed as serve")
        };
        assert_eq!(args.addr.to_string(), "127.0.0.1:8080");
        assert!(args.frames.is_none() && args.stereo.is_none() && args.rig.is_none());
        assert!(args.truth.is_none() && !args.no_truth);
        // One shape source at a time.
        assert!(
            Cli::try_parse_from(["cathsense", "serve", "--rig", "aa", "--frames", "f"]).is_err()
        );
    }

    #[test]
    fn estimate_reads_a_tip_curve_and_names_what_is_wrong() {
        let cli = Cli::try_parse_from([
            "cathsense",
            "estimate",
            "--tip-curve",
            "30, 60",
            "--pool-port",
        ])
        .unwrap();
        let Command::Estimate(args) = cli.command else {
            panic!("parsed as estimate")
        };
        assert!(args.pool_port);
        let curve = args.tip_curve.unwrap();
        assert_eq!((curve.length_mm, curve.angle_deg), (30.0, 60.0));
        for (bad, says) in [
            ("30", "LENGTH_MM,ANGLE_DEG"),
            ("x,60", "LENGTH_MM"),
            ("0,60", "positive"),
            ("30,999", "ANGLE_DEG"),
        ] {
            let error = Cli::try_parse_from(["cathsense", "estimate", "--tip-curve", bad])
                .unwrap_err()
                .to_string();
            assert!(error.contains(says), "{bad}: {error}");
        }
    }

    #[test]
    fn estimate_reads_a_calibrated_port_and_names_what_is_wrong() {
        let cli =
            Cli::try_parse_from(["cathsense", "estimate", "--port", "1, 2, 3, 0, 0, 2"]).unwrap();
        let Command::Estimate(args) = cli.command else {
            panic!("parsed as estimate")
        };
        let port = args.port.port.unwrap();
        assert_eq!(port.position_mm, nalgebra::Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(port.tangent, nalgebra::Vector3::z());
        assert_eq!(args.port.port_sd, None);
        let prior = args.port.prior().unwrap();
        assert_eq!((prior.position_sd_mm, prior.tangent_sd_rad), (0.2, 0.02));
        // serve takes the same pose for its live balance.
        let cli = Cli::try_parse_from([
            "cathsense",
            "serve",
            "--port",
            "60,0,0,0,0,1",
            "--port-sd",
            "0.1,0.01",
        ])
        .unwrap();
        let Command::Serve(args) = cli.command else {
            panic!("parsed as serve")
        };
        assert_eq!(args.port.prior().unwrap().tangent_sd_rad, 0.01);
        for (flags, says) in [
            (&["--port", "0,0,0,1,0"][..], "X,Y,Z,TX,TY,TZ"),
            (&["--port", "0,0,q,1,0,0"], "Z `q`"),
            (&["--port", "0,0,0,0,0,0"], "tangent"),
            (&["--port", "0,0,0,1,0,0", "--port-sd", "0.1"], "MM,RAD"),
            (
                &["--port", "0,0,0,1,0,0", "--port-sd", "0.1,-1"],
                "positive",
            ),
            (&["--port-sd", "0.1,0.01"], "--port"),
            (&["--port", "0,0,0,1,0,0", "--pool-port"], "--pool-port"),
        ] {
            let error = Cli::try_parse_from(["cathsense", "estimate"].iter().chain(flags))
                .unwrap_err()
                .to_string();
            assert!(error.contains(says), "{flags:?}: {error}");
        }
    }

    #[test]
    fn truth_and_no_truth_conflict() {
        assert!(Cli::try_parse_from(["cathsense", "serve", "--truth", "x", "--no-truth"]).is_err());
    }
}
