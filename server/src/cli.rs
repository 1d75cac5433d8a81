//! The `cathsense` command line.

use clap::{Args, Parser, Subcommand};
use std::net::SocketAddr;
use std::path::PathBuf;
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
    /// source replays a recorded frames file (JSON Lines, DESIGN.md) at its
    /// own timestamps, looping, with a ground-truth file beside it replayed as
    /// the reference force sensor; or, with --stereo, segments and
    /// triangulates live stereo images.
    Serve(ServeArgs),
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
    Fit(FitArgs),
    /// Estimate contact and insertion forces of every frame (JSON Lines).
    ///
    /// Fits each frame's centerline, then runs the force estimator. One line
    /// per frame: t, method, insertion_force (N, |base_force|), axial_force
    /// (N, signed, positive when the vessel resists insertion), base_force
    /// (N, force of the port on the catheter), base_moment (N*mm), contacts
    /// [{s, position mm, force N on the catheter}], tip_force (N), friction
    /// (N), residual (N*mm), uncertainty (N, 1 sigma), elapsed_ms. A frame
    /// that cannot be estimated gives {"t", "valid": false, "reason"}.
    Estimate(EstimateArgs),
    /// Benchmark a stage: accuracy against ground truth and latency per frame.
    ///
    /// `bench estimators`: every built estimator on frames made by the forward
    /// rod (1-3 contacts, stereo noise), on the sample insertion's recorded
    /// truth and on Table 5.1's steerable sections; prints MAE and max error
    /// (N), loci found within 5 % of the length, median and p95 latency (ms).
    /// Run the release build for meaningful times.
    Bench(BenchArgs),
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
    /// run.json (phantom with its port pose and sources, catheter, cameras, seed, timings) and
    /// force_trace.png. Deterministic for a given seed.
    Simulate(SimulateArgs),
    /// TorMag haptic brake tools (thesis Ch. 7).
    ///
    /// `tormag plan --force N`: the roller torque (mNm) for a desired force on
    /// the catheter, the magnet separation (mm) that renders it on the MRE's
    /// calibration curve (Eq. 204), and whether the device can render it;
    /// printed as one JSON object {force_n, torque_mNm, separation_mm,
    /// feasible, rendered_force_n, reason?}.
    Tormag(TormagArgs),
    /// Catheter library tools: `catheter identify` measures EI from a bench
    /// test (three-point bending or cantilever force-displacement CSV) with
    /// its uncertainty and can save the catheter into the library;
    /// `catheter list` shows the library.
    Catheter(CatheterArgs),
    /// Run a simulated device on a fresh pseudo-terminal, for bench tests of
    /// `serve --robot/--tormag/--dc-motor` without hardware.
    ///
    /// Prints `simulated DEVICE on /dev/pts/N` on stdout, then serves the
    /// device's protocol until Ctrl-C: robot (CSR1: PID axes, encoders,
    /// limits, e-stop), tormag (TMG1: the identified drive under the
    /// separation PID, torque sensor on the Eq. 204 curve), dc-motor (DCM1:
    /// the 1 kHz current loop on the simulated motor, 300 ms watchdog).
    SimulateDevice(SimulateDeviceArgs),
    /// MiCarp wrist rotation sensor tools (thesis Ch. 6).
    ///
    /// `micarp calibrate`: relative rotation of the two IMU boards (Kabsch,
    /// orthonormal by construction), accelerometer offsets, gyro biases, the
    /// catheter axis and the grasp threshold from a recording. `micarp
    /// angles`: per sample {t, angle_deg, grasp, increment_deg, valid}, the
    /// signed, unwrapped rotation about the catheter axis. Input lines:
    /// {"t" s, "a1" [g], "a2" [g], "w1" [rad/s]?, "w2" [rad/s]?, "pressure_v" V}.
    Micarp(MicarpArgs),
    /// Calibrate a stereo camera pair from checkerboard image pairs.
    ///
    /// Finds the board's inner corners in each pair (sub-pixel), calibrates
    /// each camera and the pair (OpenCV pinhole model with distortion) and
    /// fits the thesis's linear 3x5 mapping Psi to the same corners. Reports
    /// per-axis RMS (mm) and R^2 on stderr and as JSON on stdout; the world
    /// frame is the board of the first usable pair.
    Calibrate(CalibrateArgs),
    /// Triangulate the catheter's centerline from one stereo image pair.
    ///
    /// Segments the catheter in each image against its reference (the same
    /// camera's image without the catheter), orders it from the port to the
    /// tip, pairs the two views and triangulates. Prints one frames line
    /// {"t", "points": [[x,y,z] mm, port first]} that `fit` reads.
    Triangulate(TriangulateArgs),
}

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Inner corners of the checkerboard, columns x rows (the thesis: 19x12).
    #[arg(long, value_parser = crate::stereo_cli::parse_board, value_name = "WxH")]
    pub board: [u32; 2],
    /// Side of one square, mm (the thesis: 20).
    #[arg(long, value_name = "MM")]
    pub square: f64,
    /// Folder of image pairs: left/ and right/ subfolders, or files named
    /// *left* and *right*; paired in name order.
    #[arg(long, value_name = "DIR")]
    pub pairs: PathBuf,
    /// Where to write the calibration JSON.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Stereo model of `triangulate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StereoModelArg {
    /// Calibrated pinhole cameras, epipolar correspondence.
    Pinhole,
    /// The thesis's linear Psi (Eq. 43), equal-arc-length correspondence.
    Psi,
}

#[derive(Debug, Args)]
pub struct TriangulateArgs {
    /// Calibration JSON written by `calibrate`.
    #[arg(long, value_name = "FILE")]
    pub calibration: PathBuf,
    /// Left camera image.
    #[arg(long, value_name = "IMG")]
    pub left: PathBuf,
    /// Right camera image (not with --monoplane).
    #[arg(long, value_name = "IMG", required_unless_present = "monoplane")]
    pub right: Option<PathBuf>,
    /// Left camera image of the scene without the catheter.
    #[arg(long, value_name = "IMG")]
    pub left_reference: PathBuf,
    /// Right camera image of the scene without the catheter.
    #[arg(long, value_name = "IMG", required_unless_present = "monoplane")]
    pub right_reference: Option<PathBuf>,
    /// Port (catheter entry) in the left image, px; default: the catheter
    /// end nearest the image border.
    #[arg(long, value_name = "X,Y")]
    pub left_port: Option<String>,
    /// Port in the right image, px; default as for the left.
    #[arg(long, value_name = "X,Y")]
    pub right_port: Option<String>,
    #[arg(long, value_enum, default_value_t = StereoModelArg::Pinhole)]
    pub model: StereoModelArg,
    /// Points along the centerline, at most.
    #[arg(long, default_value_t = 400, value_parser = clap::value_parser!(u32).range(2..=100000), value_name = "N")]
    pub points: u32,
    /// Timestamp written into the output line, s.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub t: f64,
    /// One view only (a single camera or a fluoroscope): back-project the
    /// left image's centerline onto the calibration world's z = 0 plane
    /// (the first calibration board's plane), giving a planar shape.
    #[arg(long, conflicts_with_all = ["right", "right_reference", "right_port"])]
    pub monoplane: bool,
    /// Write an overlay image (segmentation and centerline of both views).
    #[arg(long, value_name = "PNG")]
    pub overlay: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct MicarpArgs {
    #[command(subcommand)]
    pub command: MicarpCommand,
}

#[derive(Debug, Subcommand)]
pub enum MicarpCommand {
    /// Calibrate from a recording (move the wristband through its range,
    /// include a few seconds at rest and some catheter rolls).
    Calibrate {
        #[arg(long, value_name = "FILE")]
        input: PathBuf,
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Rotation angles and robot increments of a recording.
    Angles {
        #[arg(long, value_name = "FILE")]
        calibration: PathBuf,
        #[arg(long, value_name = "FILE")]
        input: PathBuf,
        /// default (signed, unwrapped rotation about the catheter axis from
        /// gravity and gyros) or published (the thesis's roll/pitch, offline
        /// yaw targets and 4-10-2 network, unsigned spatial angle: a labelled
        /// reproduction; needs --training).
        #[arg(long, default_value = "default", value_name = "METHOD")]
        method: String,
        /// The calibration recording the published network is trained on.
        #[arg(long, value_name = "FILE")]
        training: Option<PathBuf>,
    },
}

#[derive(Debug, Args)]
pub struct CatheterArgs {
    #[command(subcommand)]
    pub command: CatheterCommand,
}

#[derive(Debug, Subcommand)]
pub enum CatheterCommand {
    /// EI from force-displacement records (CSV with a header naming
    /// `displacement_mm` and `force_n`; `#` comments), one file per sample:
    /// the slope by least squares within small-deflection theory, EI =
    /// k L^3 / 48 (three-point) or k L^3 / 3 (cantilever), its relative
    /// uncertainty from the slope (or the samples' scatter) and the span.
    /// Prints one JSON object; `--save ID` writes the catheter (geometry of
    /// `--geometry`, E = EI / I) into the library as ID.json.
    Identify {
        /// three-point or cantilever.
        #[arg(long, default_value = "three-point", value_name = "TEST")]
        test: String,
        /// Support span (three-point) or free length (cantilever), mm.
        #[arg(long, value_name = "MM", allow_negative_numbers = true)]
        span: f64,
        /// 1-sigma uncertainty of the span, mm.
        #[arg(long, default_value_t = 0.5, value_name = "MM")]
        span_sigma: f64,
        /// Force-displacement CSV of one sample; repeat for several.
        #[arg(long, value_name = "FILE", required = true)]
        input: Vec<PathBuf>,
        /// The catheter whose geometry the measured EI completes.
        #[arg(long, default_value = "runway-6fr", value_name = "ID|FILE")]
        geometry: String,
        /// Save the identified catheter into the library under this id.
        #[arg(long, value_name = "ID")]
        save: Option<String>,
        /// The library folder (default: $CATHSENSE_CATHETERS, else
        /// $XDG_DATA_HOME/cathsense/catheters, else
        /// ~/.local/share/cathsense/catheters).
        #[arg(long, value_name = "DIR")]
        library: Option<PathBuf>,
    },
    /// The built-in catheters and the library's, one JSON line each (id,
    /// EI, its uncertainty, where it comes from).
    List {
        #[arg(long, value_name = "DIR")]
        library: Option<PathBuf>,
    },
}

#[derive(Debug, Args)]
pub struct SimulateDeviceArgs {
    /// robot, tormag or dc-motor.
    pub device: String,
    /// Robot: starting insertion, mm.
    #[arg(long, default_value_t = 40.0, value_name = "MM")]
    pub insertion: f64,
    /// DC motor: roller speed from the surgeon's pushing, rad/s.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "RAD_S",
        allow_negative_numbers = true
    )]
    pub roller_speed: f64,
    /// TorMag: seed of the torque sensor's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct TormagArgs {
    #[command(subcommand)]
    pub command: TormagCommand,
}

#[derive(Debug, Subcommand)]
pub enum TormagCommand {
    /// Torque and magnet separation for a desired feedback force.
    Plan {
        /// Desired force on the catheter, N.
        #[arg(long, value_name = "N", allow_negative_numbers = true)]
        force: f64,
        /// Calibration curve JSON (fields of Eq. 204: a1_mnm, a2, a3, a4,
        /// exponent, separation_min_mm, separation_max_mm,
        /// roller_diameter_mm); default: the published MRE-40 curve.
        #[arg(long, value_name = "FILE")]
        curve: Option<PathBuf>,
    },
    /// The MRE ring's magnetoelastic model (Sec. 7.2.4-7.2.8, re-derived:
    /// radial equilibrium in plane stress under the field b_R = a(s)/R), a
    /// design tool: field, contact stress, displacements, resistant torque
    /// and rendered force, one JSON line per separation. mu_d and mu_r are
    /// fitted to Table 7.6 unless given.
    Model {
        /// mre10, mre20 or mre40.
        #[arg(long, default_value = "mre40", value_name = "MRE")]
        mre: String,
        /// Magnet separation, mm (45-95); default: the six separations of
        /// Table 7.6, each beside its measured torque.
        #[arg(long, value_name = "MM", allow_negative_numbers = true)]
        separation: Option<f64>,
        /// Dynamic friction coefficient MRE-iron (default: fitted).
        #[arg(long, value_name = "MU", allow_negative_numbers = true)]
        mu_d: Option<f64>,
        /// Relative permeability of the MRE (default: 1 + c phi, c fitted).
        #[arg(long, value_name = "MU", allow_negative_numbers = true)]
        mu_r: Option<f64>,
    },
}

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Target: lsa, bca or aa.
    #[arg(long, value_name = "ID")]
    pub scenario: String,
    /// Seed of the operator's variability, the sensor noise and the images.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Longest run, s (the run ends one second after the target is reached).
    #[arg(long, default_value_t = 150.0, value_name = "S")]
    pub duration: f64,
    /// Camera (and simulation) rate, Hz.
    #[arg(long, default_value_t = 30.0, value_name = "HZ")]
    pub rate: f64,
    /// Also write the rendered stereo images (PNG) to OUT/images.
    #[arg(long)]
    pub images: bool,

    /// Also write the rod's own centerline into truth.jsonl (`centerline`:
    /// node positions from the port to the tip, mm, the frames' frame): the
    /// shape the image pipeline should have seen, to tell its errors from
    /// an estimator's.
    #[arg(long)]
    pub truth_centerline: bool,
    /// Image size of both cameras, pixels.
    #[arg(long, default_value = "1920x1080", value_name = "WxH")]
    pub size: String,
    /// Capture skew of the right camera (unsynchronised USB cameras), ms.
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    pub skew_ms: f64,
    /// Shutter time as a fraction of the frame interval: the catheter's
    /// motion during it blurs the images (0: none).
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub exposure: f64,
    /// Phantom friction: dry (the thesis's phantom) or wet.
    #[arg(long, default_value = "dry")]
    pub friction: String,
    /// Catheter: a built-in id or a catheter JSON file.
    #[arg(long, default_value = "runway-6fr", value_name = "ID|FILE")]
    pub catheter: String,
    /// Phantom: the built-in thesis-aorta or a phantom JSON file.
    #[arg(long, default_value = "thesis-aorta", value_name = "ID|FILE")]
    pub phantom: String,
    /// Output directory (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// What `bench` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchTarget {
    /// The force estimators.
    Estimators,
}

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    #[arg(value_enum)]
    pub target: BenchTarget,
    /// Forward-rod frames for `balance`.
    #[arg(long, default_value_t = 24)]
    pub cases: usize,
    /// Seed of the load cases and the noise.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Recorded frames to estimate against `--sample-truth` (skipped if absent).
    #[arg(
        long,
        default_value = "data/sample-insertion.frames.jsonl",
        value_name = "FILE"
    )]
    pub sample_frames: PathBuf,
    #[arg(
        long,
        default_value = "data/sample-insertion.truth.jsonl",
        value_name = "FILE"
    )]
    pub sample_truth: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Forward-rod frames to run ifem-published on (its published swarm
    /// costs minutes per frame; 0 leaves it out).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub published_ifem: usize,
}

#[derive(Debug, Args)]
pub struct EstimateArgs {
    /// Estimator: balance (the moment balance along the rod, the default),
    /// icord (thesis Ch. 4 made well posed: Gaussian loads, the balance
    /// along the whole rod, parallel particle swarms over the loci), ifem
    /// (thesis Ch. 3: the nonlinear beam FEM inverted by Gauss-Newton) or
    /// steerable (tip force of a tendon-driven section from its tip position,
    /// thesis Ch. 5; needs each frame's tip_moment); icord-published (Ch. 4
    /// as printed: a labelled reproduction, degenerate, NOTES.md) and
    /// ifem-published (Ch. 3's particle swarm: a labelled reproduction,
    /// minutes per frame). A frame's tip_moment (N*mm) acts
    /// about the bending-plane normal d1(0) x (tip - port): positive bends
    /// the catheter the way it is bent.
    #[arg(long, default_value = "balance", value_name = "METHOD")]
    pub method: String,
    /// Catheter: a built-in id (runway-6fr) or a catheter JSON file; its EI
    /// scales every force.
    #[arg(
        long,
        default_value = "data/sample-insertion.catheter.json",
        value_name = "ID|FILE"
    )]
    pub catheter: String,
    /// Kinetic friction coefficient of the contacts (balance, icord,
    /// ifem): each contact carries mu |f_n| against the material velocity,
    /// from the previous frame (the rig's dry contacts: 0.28; lubricated
    /// catheters on vessel: about 0.04). 0: frictionless.
    #[arg(long, default_value_t = 0.0, value_name = "MU", value_parser = parse_friction)]
    pub friction: f64,
    /// Take the port as fixed (balance): the port pose of balance's model
    /// (where its loaded rod starts, and its tangent) is pooled over the
    /// first 25 frames, read with the port free, and weighs in as a prior
    /// on every frame after (a port that jumps restarts the pool). On
    /// forward-rod frames through one clamp the error halves (0.038-0.044
    /// to 0.018-0.020 N). A pre-curved tip (`--tip-curve`) is measured
    /// against the fit from s_min and gives the pool nothing: read with the
    /// port free. Off by default: the port must not move.
    #[arg(long, conflicts_with = "port")]
    pub pool_port: bool,
    #[command(flatten)]
    pub port: PortArgs,
    /// A pre-curved tip, "LENGTH_MM,ANGLE_DEG" (balance): the distal
    /// LENGTH_MM bent by ANGLE_DEG at rest, in a plane the estimator finds;
    /// its rest curvature is not a load. The simulated rig's catheter:
    /// 30,60.
    #[arg(long, value_name = "LENGTH_MM,ANGLE_DEG", value_parser = parse_tip_curve)]
    pub tip_curve: Option<estimators::catheter::TipCurve>,
    /// Frames JSON Lines file, or - for standard input.
    #[arg(long, default_value = "-", value_name = "FILE|-")]
    pub input: String,
}

/// Centerline model of `fit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CurveModelArg {
    /// The single Bezier where it fits to the noise level, else composite.
    Auto,
    /// The published single Bezier of degree <= 10 (thesis Eq. 47-51).
    Bezier,
    /// Composite quintic B-spline with continuous curvature.
    Composite,
}

#[derive(Debug, Args)]
pub struct FitArgs {
    /// Catheter: a built-in id (runway-6fr) or a catheter JSON file; frames
    /// whose inserted length exceeds its length are marked invalid.
    #[arg(
        long,
        default_value = "data/sample-insertion.catheter.json",
        value_name = "ID|FILE"
    )]
    pub catheter: String,

    /// Frames JSON Lines file, or - for standard input (read line by line,
    /// so `fit` works in a live pipe).
    #[arg(long, default_value = "-", value_name = "FILE|-")]
    pub input: String,

    /// Samples per frame, evenly spaced in normalised arc length.
    #[arg(long, default_value_t = 21, value_parser = clap::value_parser!(u32).range(2..=10000), value_name = "N")]
    pub samples: u32,

    /// Centerline model.
    #[arg(long, value_enum, default_value_t = CurveModelArg::Auto)]
    pub model: CurveModelArg,

    /// Per-axis RMS noise of the points, mm (e.g. the stereo calibration's
    /// reprojection RMS); default: estimated from each frame.
    #[arg(long, value_name = "MM")]
    pub noise_mm: Option<f64>,
}

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on; port 0 picks a free port (the chosen address is
    /// printed on stdout as `cathsense listening on http://...`).
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "IP:PORT")]
    pub addr: SocketAddr,

    /// Frames file to replay instead of the simulated rig: one JSON object
    /// per line, {"t": s, "points": [[x,y,z] mm, port first],
    /// "inserted_length": mm?, "tip_moment": N*mm?} (e.g.
    /// data/sample-insertion.frames.jsonl).
    #[arg(long, value_name = "FILE", conflicts_with = "rig")]
    pub frames: Option<PathBuf>,

    /// Scenario of the simulated rig, the default shape source: lsa, bca or
    /// aa, repeated with a new seed after each arrival; or interactive, where
    /// the console's robot controls (POST /api/v1/robot/target) drive it. Its cameras render
    /// 960x540 (decimated from simulate's 1080p) and go through the real
    /// stereo pipeline; its Mini40 is the reference force sensor.
    #[arg(long, value_name = "SCENARIO", conflicts_with_all = ["truth", "no_truth"])]
    pub rig: Option<String>,

    /// Ground truth replayed as the reference force sensor, one record per
    /// frame ({"t", "insertion_force" N, "base_force" [N;3], "axial_force" N}).
    /// Default: NAME.truth.jsonl beside a NAME.frames.jsonl, if it exists.
    #[arg(long, value_name = "FILE", conflicts_with = "no_truth")]
    pub truth: Option<PathBuf>,

    /// Replay no ground truth, even if one lies beside the frames file.
    #[arg(long)]
    pub no_truth: bool,

    /// Reference force sensor: an ATI Net F/T at this address (RDT over UDP,
    /// port 49152), its latest reading time-aligned with each frame.
    #[arg(long, value_name = "IP:PORT", conflicts_with_all = ["truth", "reference_csv"])]
    pub reference_netft: Option<SocketAddr>,

    /// Reference force sensor: a CSV recording (t s, fx fy fz N, optional
    /// tx ty tz N*mm) replayed at its timestamps.
    #[arg(long, value_name = "FILE", conflicts_with = "truth")]
    pub reference_csv: Option<PathBuf>,

    /// Catheter: a built-in id (runway-6fr) or a catheter JSON file
    /// ({"length" mm, "outer_diameter" mm, "inner_diameter" mm,
    /// "youngs_modulus" MPa, "poisson", "density" kg/mm^3}).
    /// Default: runway-6fr on the rig; with --frames, NAME.catheter.json
    /// beside a NAME.frames.jsonl if it exists.
    #[arg(long, value_name = "ID|FILE")]
    pub catheter: Option<String>,

    /// Shape source: stereo cameras (or their recordings) configured by a
    /// JSON file {"calibration", "source": {"cameras": [0, 1]} |
    /// {"videos": [L, R]} | {"images": [LDIR, RDIR], "fps"}, "references":
    /// [L, R], "ports_px": [[x, y], [x, y]], "model": "pinhole"|"psi"}
    /// instead of the rig.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["truth", "no_truth", "frames", "rig"])]
    pub stereo: Option<PathBuf>,

    /// Receive the MiCarp wrist sensor's datagrams on this UDP address (needs
    /// --micarp-calibration).
    #[arg(long, value_name = "IP:PORT", requires = "micarp_calibration")]
    pub micarp_udp: Option<SocketAddr>,

    /// MiCarp calibration written by `cathsense micarp calibrate`.
    #[arg(long, value_name = "FILE", requires = "micarp_udp")]
    pub micarp_calibration: Option<PathBuf>,

    /// TorMag haptic brake on this serial port (protocol TMG1): renders each
    /// estimate's axial force in the surgeon's hand. On the rig, replaces
    /// its simulated TorMag.
    #[arg(long, value_name = "PORT")]
    pub tormag: Option<PathBuf>,

    /// DC-motor haptic renderer's driver on this serial port (protocol
    /// DCM1), rendering the same force as TorMag (down to 0 N).
    #[arg(long, value_name = "PORT")]
    pub dc_motor: Option<PathBuf>,

    /// Patient robot on this serial port (protocol CSR1), with --frames or
    /// --stereo (the rig has its own): the console's robot controls
    /// (POST /api/v1/robot/target) and, with MiCarp, the surgeon's wrist
    /// drive it through the insertion interlock; its encoder's insertion is
    /// the inserted length of frames that carry none.
    #[arg(long, value_name = "PORT")]
    pub robot: Option<PathBuf>,

    /// The live force estimator: balance (the default), icord or ifem. Its
    /// estimate is the console's, TorMag's and the interlock's.
    #[arg(long, value_enum, default_value_t = crate::pipeline::LiveEstimator::Balance)]
    pub estimator: crate::pipeline::LiveEstimator,

    /// Kinetic friction coefficient of the contacts for the live
    /// estimator: each contact carries mu |f_n| against the material
    /// velocity from the previous frame. 0: frictionless. Default: on the
    /// simulated rig its dry phantom's 0.28 (most of a long insertion's
    /// force is friction: over the full left-subclavian run balance reads
    /// 0.24 N MAE with it, 0.38 N without), else 0.
    #[arg(long, value_name = "MU", value_parser = parse_friction)]
    pub friction: Option<f64>,
    /// The port's calibrated pose for the live balance (free unless given;
    /// the simulated rig's phantom port: 60,0,0,-0.0499,0,0.9988).
    #[command(flatten)]
    pub port: PortArgs,

    /// The interlock's insertion-force limit, N: insertion holds above it,
    /// or when estimates are stale or invalid, until the operator resumes.
    #[arg(long, default_value_t = 2.5, value_name = "N")]
    pub force_limit: f64,

    /// Folder with index.html and the built console bundle (pkg/).
    #[arg(long, default_value = "static", value_name = "DIR")]
    pub static_dir: PathBuf,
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
        Command::Serve(args) => crate::serve::run(args),
        Command::Fit(args) => crate::fit::run(args),
        Command::Estimate(args) => crate::estimate::run(args),
        Command::Bench(args) => crate::bench::run(args),
        Command::Simulate(args) => crate::simulate::run(args),
        Command::Tormag(args) => crate::tormag::run(args),
        Command::SimulateDevice(args) => crate::simulate_device::run(args),
        Command::Catheter(args) => crate::catheter_cli::run(args),
        Command::Micarp(args) => crate::micarp::run(args),
        Command::Calibrate(args) => crate::stereo_cli::run_calibrate(args),
        Command::Triangulate(args) => crate::stereo_cli::run_triangulate(args),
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
            eprintln!("cathsense: error: {first} (see 'cathsense --help')");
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

/// `--tip-curve LENGTH_MM,ANGLE_DEG`.
/// A kinetic friction coefficient in [0, 2).
fn parse_friction(text: &str) -> Result<f64, String> {
    let mu: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if !(mu.is_finite() && (0.0..2.0).contains(&mu)) {
        return Err(format!("a friction coefficient is in [0, 2), got {mu}"));
    }
    Ok(mu)
}

/// A calibrated port pose (`estimate`, `serve`).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct PortArgs {
    /// The port's calibrated pose (balance), "X,Y,Z,TX,TY,TZ": its position
    /// (mm, world frame) and the catheter's tangent there (any length), an
    /// introducer fixed to the table and measured once; a prior on every
    /// frame with the 1-sigma of `--port-sd`. The sample insertion's port:
    /// 0,0,0,1,0,0. With the default 1-sigma it takes `bench estimators`'
    /// errors from 0.043 to 0.040 N (forward-rod frames) and 0.011 to
    /// 0.009 N (the sample).
    #[arg(long, value_name = "X,Y,Z,TX,TY,TZ", value_parser = parse_port)]
    pub port: Option<PortPose>,
    /// 1-sigma of the calibrated port pose, "MM,RAD": per position axis and
    /// per tilt of the tangent [default: 0.2,0.02].
    #[arg(long, value_name = "MM,RAD", value_parser = parse_port_sd, requires = "port")]
    pub port_sd: Option<(f64, f64)>,
}

/// `--port-sd`'s default: 1-sigma of a calibrated port pose, (mm per axis,
/// rad per tilt).
pub const DEFAULT_PORT_SD: (f64, f64) = (0.2, 0.02);

impl PortArgs {
    /// The prior balance weighs the port's pose with, if a pose was given,
    /// with this 1-sigma (`--port-sd` or its default).
    pub fn prior(&self) -> Option<estimators::estimate::PortPrior> {
        let (position_sd_mm, tangent_sd_rad) = self.port_sd.unwrap_or(DEFAULT_PORT_SD);
        self.port.map(|pose| estimators::estimate::PortPrior {
            position_mm: pose.position_mm,
            tangent: pose.tangent,
            position_sd_mm,
            tangent_sd_rad,
        })
    }
}

/// A port's calibrated pose: position (mm) and unit tangent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PortPose {
    pub position_mm: nalgebra::Vector3<f64>,
    pub tangent: nalgebra::Vector3<f64>,
}

/// Comma-separated finite numbers, exactly `names.len()` of them, each
/// error naming the field.
fn numbers<const N: usize>(text: &str, names: [&str; N]) -> Result<[f64; N], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!(
            "expected {} ({N} numbers), got `{text}`",
            names.join(",")
        ));
    }
    let mut out = [0.0; N];
    for (k, (part, name)) in parts.iter().zip(names).enumerate() {
        out[k] = part
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{name} `{part}` is not a number"))?;
    }
    Ok(out)
}

fn parse_port(text: &str) -> Result<PortPose, String> {
    let [x, y, z, tx, ty, tz] = numbers(text, ["X", "Y", "Z", "TX", "TY", "TZ"])?;
    let tangent = nalgebra::Vector3::new(tx, ty, tz);
    let norm = tangent.norm();
    if norm == 0.0 {
        return Err(
            "the tangent TX,TY,TZ is zero: give the catheter's direction at the port".into(),
        );
    }
    Ok(PortPose {
        position_mm: nalgebra::Vector3::new(x, y, z),
        tangent: tangent / norm,
    })
}

fn parse_port_sd(text: &str) -> Result<(f64, f64), String> {
    let [mm, rad] = numbers(text, ["MM", "RAD"])?;
    if !(mm > 0.0 && rad > 0.0) {
        return Err(format!("MM and RAD are 1-sigma, positive; got {mm}, {rad}"));
    }
    Ok((mm, rad))
}

fn parse_tip_curve(text: &str) -> Result<estimators::catheter::TipCurve, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [length, angle] = parts.as_slice() else {
        return Err(format!(
            "expected LENGTH_MM,ANGLE_DEG (e.g. 30,60), got `{text}`"
        ));
    };
    let length_mm: f64 = length
        .parse()
        .map_err(|_| format!("LENGTH_MM `{length}` is not a number"))?;
    let angle_deg: f64 = angle
        .parse()
        .map_err(|_| format!("ANGLE_DEG `{angle}` is not a number"))?;
    if !(length_mm > 0.0 && length_mm.is_finite()) {
        return Err(format!("LENGTH_MM must be positive (mm), got {length_mm}"));
    }
    if !(angle_deg.is_finite() && angle_deg.abs() <= 360.0) {
        return Err(format!(
            "ANGLE_DEG must be within +-360 (deg), got {angle_deg}"
        ));
    }
    Ok(estimators::catheter::TipCurve {
        length_mm,
        angle_deg,
    })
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
