//! `cathsense serve`: load and validate the inputs, start the device plugins
//! and the pipeline, and serve the console until Ctrl-C or SIGTERM.

use crate::app::{self, AppState};
use crate::args::{parse_friction, PortArgs};
use crate::pipeline::{DeviceRegistry, Pipeline};
use crate::plugins::Plugins;
use axum::serve::ListenerExt;
use clap::Args;
use devices::micarp::calibration::MicarpCalibration;
use devices::replay::FrameReplay;
use devices::robot::controls::RobotControls;
use devices::shape_sensor::ShapeSensor;
use estimators::catheter::Catheter;
use sim::rig::plugin::{RigPlugin, RigSettings};
use sim::rig::wrist::SharedRotation;
use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::watch;
use vision::plugin::StereoPlugin;

/// What drives the simulated rig: a scripted cannulation or the console.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RigMode {
    /// Cannulate the left subclavian artery.
    Lsa,
    /// Cannulate the brachiocephalic trunk.
    Bca,
    /// Advance to the ascending aorta.
    Aa,
    /// The console's robot controls drive the robot.
    Interactive,
}

impl RigMode {
    /// The rig's scenario id.
    pub fn as_str(self) -> &'static str {
        match self {
            RigMode::Lsa => "lsa",
            RigMode::Bca => "bca",
            RigMode::Aa => "aa",
            RigMode::Interactive => sim::rig::plugin::INTERACTIVE,
        }
    }
}

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on; port 0 picks a free port (the chosen address is
    /// printed on stdout as `cathsense listening on http://...`). A
    /// non-loopback address needs an API token (`cathsense token add`).
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "IP:PORT")]
    pub addr: SocketAddr,
    /// Also serve OpenIGTLink for 3D Slicer on IP:PORT (the usual port is
    /// 18944): the tip pose as TRANSFORM, the centerline as POLYDATA, the
    /// contacts as POINT, for each frame. Off by default; without API
    /// tokens only a loopback address.
    #[arg(long, value_name = "IP:PORT")]
    pub igtl: Option<SocketAddr>,

    /// The session store, holding the API's tokens (default:
    /// $CATHSENSE_STORE, else ~/.local/share/cathsense/store.sqlite; printed
    /// at start).
    #[arg(long, value_name = "FILE")]
    pub store: Option<PathBuf>,

    /// Frames file to replay instead of the simulated rig: one JSON object
    /// per line, {"t": s, "points": [[x,y,z] mm, port first],
    /// "inserted_length": mm?, "tip_moment": N*mm?} (e.g.
    /// data/sample-insertion.frames.jsonl).
    #[arg(long, value_name = "FILE", conflicts_with = "rig")]
    pub frames: Option<PathBuf>,
    /// A recorded session of the store to stream as if live: its frames at
    /// their recorded times through the live pipeline, its reference sensor
    /// as the reference; speed, pause and seek over `PUT /api/v1/replay`;
    /// every snapshot carries `replay`.
    #[arg(long, value_name = "SESSION", conflicts_with_all = ["frames", "rig", "stereo", "truth", "no_truth"])]
    pub replay: Option<i64>,

    /// Scenario of the simulated rig, the default shape source: lsa, bca or
    /// aa, repeated with a new seed after each arrival; or interactive, where
    /// the console's robot controls (POST /api/v1/robot/target) drive it. Its cameras render
    /// at --rig-cameras and go through the real stereo pipeline; its Mini40
    /// is the reference force sensor.
    #[arg(long, value_enum, value_name = "SCENARIO", conflicts_with_all = ["truth", "no_truth"])]
    pub rig: Option<RigMode>,

    /// Image size of the simulated rig's two cameras, pixels: 1080p as
    /// `simulate` renders; a smaller size frees CPU on a slower machine
    /// and costs accuracy (the catheter's edges in fewer pixels).
    #[arg(long, default_value = "1920x1080", value_name = "WxH", value_parser = crate::args::parse_image_size,
          conflicts_with_all = ["frames", "stereo", "replay"])]
    pub rig_cameras: (u32, u32),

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
    /// force is friction), else 0.
    #[arg(long, value_name = "MU", value_parser = parse_friction)]
    pub friction: Option<f64>,
    /// The port's calibrated pose for the live balance (free unless given;
    /// the simulated rig's phantom port: 60,0,0,-0.0499,0,0.9988).
    #[command(flatten)]
    pub port: PortArgs,

    /// A registered vessel model for the live balance (the phantom's
    /// tube-network JSON with its declared registration RMS): contacts only
    /// where a wall is in reach, along its normal. On the simulated rig, by
    /// default, its phantom as a lab would have registered it (a 1 mm,
    /// 1 deg registration error drawn with the rig's first seed).
    #[arg(long, value_name = "FILE", conflicts_with = "no_vessels")]
    pub vessels: Option<PathBuf>,

    /// No vessel model, even on the simulated rig.
    #[arg(long)]
    pub no_vessels: bool,

    /// The interlock's insertion-force limit, N: insertion holds above it,
    /// or when estimates are stale or invalid, until the operator resumes.
    #[arg(long, default_value_t = 2.5, value_name = "N")]
    pub force_limit: f64,

    /// Folder with index.html and the built console bundle (pkg/).
    #[arg(long, default_value = "static", value_name = "DIR")]
    pub static_dir: PathBuf,
}

/// Kernel send buffer of each connection. Left to autotuning, Linux lets a
/// client that falls behind queue megabytes (seconds) of stale snapshots;
/// bounded, a lagging console is at most a few snapshots behind live and the
/// server skips the rest for it (slow clients drop frames).
const SEND_BUFFER_BYTES: usize = 64 * 1024;

/// Runs `cathsense serve`; errors are one-line messages for the operator.
pub fn run(args: ServeArgs) -> crate::error::Result<()> {
    limit_malloc_arenas();
    let catheter = crate::inputs::load_catheter(&catheter_spec(&args))?;
    let on_rig = args.frames.is_none() && args.stereo.is_none() && args.replay.is_none();
    if args.robot.is_some() && on_rig {
        return Err(
            "--robot drives a robot of its own, with --frames or --stereo; the simulated rig has its own robot"
                .into(),
        );
    }
    if !(args.force_limit.is_finite() && args.force_limit > 0.0) {
        return Err(format!(
            "--force-limit must be a force in N (> 0), got {}",
            args.force_limit
        )
        .into());
    }
    // Who may call the API is settled before any device starts.
    let store = open_store(&args)?;
    let (sensor, rig, replay) = shape_sensor(&args, &catheter, &store.0)?;
    if !args.static_dir.join("index.html").is_file() {
        return Err(format!(
            "{}: no index.html: is --static-dir the repository's static/ folder?",
            args.static_dir.display()
        )
        .into());
    }
    if !args.static_dir.join("pkg").is_dir() {
        tracing::warn!(
            "{}/pkg is missing: the console bundle is not built (run scripts/setup)",
            args.static_dir.display()
        );
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    runtime.block_on(serve(args, catheter, (sensor, rig, replay), store))
}

/// glibc gives each allocating thread an arena of its own, up to eight per
/// core, and the server's threads (runtime workers, devices, rig, recorder)
/// then fragment their memory over hours; two arenas keep its resident
/// memory flat under load (`cathsense bench soak`).
fn limit_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; called before any
    // of the server's threads start.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 2);
    }
}

/// `--catheter`, else the catheter file beside a replayed frames file, else
/// the rig's RunWay 6Fr.
fn catheter_spec(args: &ServeArgs) -> String {
    if let Some(spec) = &args.catheter {
        return spec.clone();
    }
    if let Some(frames) = &args.frames {
        if let Some(stem) = frames
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".frames.jsonl"))
        {
            let beside = frames.with_file_name(format!("{stem}.catheter.json"));
            if beside.is_file() {
                return beside.display().to_string();
            }
        }
    }
    estimators::catheter::RUNWAY_6FR.to_string()
}

/// The default scenario of the rig.
const DEFAULT_RIG_MODE: RigMode = RigMode::Aa;

/// The shape source: the stereo plugin with `--stereo`, the frames replay
/// with `--frames` (its ground truth as the reference force sensor), else
/// the simulated rig.
/// The shape sensor, the rig's catheter rotation when it is the rig, and
/// the replay's controls when it replays.
type ShapeSource = (
    Box<dyn ShapeSensor>,
    Option<(SharedRotation, RobotControls)>,
    Option<crate::pipeline::Replay>,
);

fn shape_sensor(
    args: &ServeArgs,
    catheter: &Catheter,
    store: &crate::store::Store,
) -> Result<ShapeSource, String> {
    if let Some(id) = args.replay {
        return session_replay(store, id);
    }
    if let Some(config) = &args.stereo {
        let plugin = StereoPlugin::load(config)?;
        tracing::info!("stereo shape sensor from {}", config.display());
        return Ok((Box::new(plugin), None, None));
    }
    let Some(frames) = &args.frames else {
        let scenario = args.rig.unwrap_or(DEFAULT_RIG_MODE).as_str();
        let settings = RigSettings {
            force_limit_n: args.force_limit,
            width_px: args.rig_cameras.0,
            height_px: args.rig_cameras.1,
            ..RigSettings::new(scenario, catheter.clone())?
        };
        tracing::info!(scenario, "simulated rig");
        let plugin = RigPlugin::new(settings);
        let handles = (plugin.rotation(), plugin.controls());
        return Ok((Box::new(plugin), Some(handles), None));
    };
    let truth = truth_path(args, frames);
    let replay = FrameReplay::load(frames, truth.as_deref()).map_err(|e| e.to_string())?;
    tracing::info!(
        frames = replay.frame_count(),
        loop_s = replay.loop_period_s(),
        truth = ?truth,
        "replaying {}",
        frames.display()
    );
    let controls = crate::pipeline::Replay {
        controls: replay.controls(),
        source: frames.display().to_string(),
        session_id: None,
    };
    Ok((Box::new(replay), None, Some(controls)))
}

/// Recorded session `id` as a replay: its frames at their recorded times,
/// its reference sensor's forces as the reference when every frame has one.
fn session_replay(store: &crate::store::Store, id: i64) -> Result<ShapeSource, String> {
    let detail = store
        .session(id)
        .map_err(|e| e.to_string())?
        .ok_or(format!(
            "--replay {id}: no session {id} in {}",
            store.path().display()
        ))?;
    let rows = store.frames(id).map_err(|e| e.to_string())?;
    if rows.is_empty() {
        return Err(format!("--replay {id}: session {id} recorded no frames"));
    }
    let mut frames = Vec::with_capacity(rows.len());
    for row in &rows {
        let points_mm = serde_json::from_str(&row.points_mm)
            .map_err(|e| format!("--replay {id}: frame at {} s: points: {e}", row.t_s))?;
        frames.push(devices::input::Frame {
            t_s: row.t_s,
            points_mm,
            inserted_length_mm: row.inserted_length_mm,
            tip_moment_nmm: None,
        });
    }
    let truth: Option<Vec<devices::input::TruthRecord>> = rows
        .iter()
        .map(|r| {
            let insertion = r.reference_insertion_force_n?;
            // Sessions before schema 5 kept no axial component.
            let axial = r.reference_axial_force_n.unwrap_or(0.0);
            Some(devices::input::TruthRecord {
                t_s: r.t_s,
                insertion_force_n: insertion,
                base_force_n: [insertion, 0.0, 0.0],
                axial_force_n: axial,
            })
        })
        .collect();
    let source = format!("session {id}: {}", detail.info.name);
    let replay = FrameReplay::new(
        &source,
        frames,
        truth.map(|t| (format!("{source} reference"), t)),
    )
    .map_err(|e| e.to_string())?;
    tracing::info!(frames = rows.len(), "replaying {source}");
    let controls = crate::pipeline::Replay {
        controls: replay.controls(),
        source,
        session_id: Some(id),
    };
    Ok((Box::new(replay), None, Some(controls)))
}

/// `--truth`, or NAME.truth.jsonl beside NAME.frames.jsonl unless `--no-truth`.
fn truth_path(args: &ServeArgs, frames: &Path) -> Option<PathBuf> {
    if args.no_truth {
        return None;
    }
    if let Some(path) = &args.truth {
        return Some(path.clone());
    }
    let name = frames.file_name()?.to_str()?;
    let stem = name.strip_suffix(".frames.jsonl")?;
    let beside = frames.with_file_name(format!("{stem}.truth.jsonl"));
    beside.is_file().then_some(beside)
}

/// The live estimator's kinetic friction coefficient: `--friction`, else
/// the simulated rig's phantom's when the rig is the shape source, else
/// none.
fn live_friction(given: Option<f64>, rig_present: bool) -> f64 {
    given.unwrap_or(if rig_present {
        sim::rig::plugin::PHANTOM_FRICTION.mu_kinetic
    } else {
        0.0
    })
}

async fn serve(
    args: ServeArgs,
    catheter: Catheter,
    (sensor, rig, replay): ShapeSource,
    (store, has_tokens): (crate::store::Store, bool),
) -> crate::error::Result<()> {
    let started = Instant::now();
    let listener = tokio::net::TcpListener::bind(args.addr)
        .await
        .map_err(|e| format!("cannot listen on {}: {e}", args.addr))?;
    let local = listener
        .local_addr()
        .map_err(|e| format!("cannot read the bound address: {e}"))?;

    let calibration = sensor.calibration();
    let mut plugins = Plugins::new(sensor.health());
    let rig_present = rig.is_some();
    if let Some((rotation, controls)) = rig {
        if args.micarp_udp.is_none() {
            crate::simulators::wristband(&mut plugins, rotation).await?;
        }
        plugins.robot = Some(controls);
    }
    if let (Some(addr), Some(path)) = (args.micarp_udp, &args.micarp_calibration) {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        let calibration = MicarpCalibration::from_json(&path.display().to_string(), &text)?;
        let local = plugins.micarp(addr, &calibration).await?;
        tracing::info!("MiCarp on udp {local}");
    }
    if let Some(port) = &args.tormag {
        tracing::info!("TorMag on {}", port.display());
        plugins.tormag(port.clone());
    } else if rig_present {
        crate::simulators::tormag(&mut plugins)?;
    }
    if let Some(port) = &args.dc_motor {
        tracing::info!("DC-motor renderer on {}", port.display());
        plugins.dc_motor(port.clone());
    }
    if let Some(port) = &args.robot {
        // A robot of its own (not the rig's): the console and the wrist
        // drive it through the interlock.
        tracing::info!(
            "patient robot on {} (interlock at {} N)",
            port.display(),
            args.force_limit
        );
        plugins.operated_robot(port.clone(), args.force_limit, catheter.length_mm);
    }
    if let Some(addr) = args.reference_netft {
        plugins.netft(addr).await?;
    } else if let Some(path) = &args.reference_csv {
        plugins.reference_csv(path)?;
    }
    let devices = DeviceRegistry::new(plugins.health.clone());
    let robot_controls = plugins.robot.clone();
    let info = crate::inputs::catheter_info(&catheter);
    let mut pipeline = Pipeline::new(started, info.clone(), devices.clone())
        .with_estimator(args.estimator)
        .with_friction(live_friction(args.friction, rig_present));
    if let Some(replay) = &replay {
        pipeline = pipeline.with_replay(replay.clone());
    }
    // The simulated rig's catheter has a pre-curved tip: the live
    // estimator is told, so its rest curvature is not read as a load.
    let tip_curve = rig_present.then_some(sim::rig::plugin::SCENARIO_TIP);
    if let Some(curve) = tip_curve {
        pipeline = pipeline.with_tip_curve(curve);
    }
    // The port's pose when given; the rig's phantom port is not the
    // default (a fitted end bent by the tip point on the silhouette's cap,
    // pinned at the port, reads as a load near it).
    if let Some(prior) = args.port.prior() {
        pipeline = pipeline.with_port(prior);
    }
    let vessels = match &args.vessels {
        Some(path) => Some((
            crate::inputs::load_vessels(path)?,
            path.display().to_string(),
        )),
        None if rig_present && !args.no_vessels => Some((
            sim::rig::plugin::registered_vessels(),
            "the rig's registered phantom".to_string(),
        )),
        None => None,
    };
    let vessel_model = vessels.as_ref().map(|(_, source)| source.clone());
    let vessels_drawn = vessels.as_ref().map(|(tree, source)| {
        Arc::new(protocol::VesselModel {
            source: source.clone(),
            name: tree.spec.name.clone(),
            vessels: tree
                .spec
                .vessels
                .iter()
                .map(|v| protocol::VesselTube {
                    name: v.name.clone(),
                    points_mm: v.points.clone(),
                })
                .collect(),
        })
    });
    // A session keeps the vessel model itself, so it can be re-analysed.
    let vessel_spec = vessels.as_ref().map(|(tree, _)| tree.spec.clone());
    if let Some((tree, _)) = vessels {
        tracing::info!(vessels = tree.spec.vessels.len(), "vessel model");
        pipeline = pipeline.with_anatomy(estimators::estimate::anatomy::Anatomy::declared(
            tree,
            0.5 * catheter.outer_diameter_mm,
            true,
        ));
    }
    let interrupted = store.recover_interrupted().map_err(|e| e.to_string())?;
    if interrupted > 0 {
        tracing::warn!(
            "{interrupted} session(s) left recording by a stopped server are now incomplete"
        );
    }
    let recorder = crate::recorder::Recorder::spawn(store.path())?;
    let pipeline = pipeline.with_recorder(recorder.clone());
    let session_config = serde_json::json!({
        "catheter": &info,
        "estimator": args.estimator.name(),
        "source": if let Some(frames) = &args.frames {
            format!("frames {}", frames.display())
        } else if let Some(stereo) = &args.stereo {
            format!("stereo {}", stereo.display())
        } else {
            format!("simulated rig, scenario {}", args.rig.unwrap_or(DEFAULT_RIG_MODE).as_str())
        },
        "vessel_model": &vessel_model,
        "vessels": &vessel_spec,
        "tip_curve": &tip_curve,
        "calibration": &calibration,
        "friction_mu": live_friction(args.friction, rig_present),
        "force_limit_n": args.force_limit,
    });
    let settings = protocol::EstimatorSettings {
        vessel_model,
        port_prior: args.port.port.map(|p| format!("{p:?}")),
        ..pipeline.estimator_settings()
    };
    let (settings_tx, settings_rx) = watch::channel(settings);
    let pipeline = pipeline
        .with_settings(settings_rx)
        .with_haptic_samplers(std::mem::take(&mut plugins.haptic_samplers));
    let haptics = Arc::new(watch::channel(crate::actuation::default_haptics()).0);
    plugins.haptics_settings = Some(haptics.clone());
    let (mut pipeline, _operated) = plugins.attach(pipeline);
    let estimates = pipeline.estimates();
    let (snapshot_tx, snapshot_rx) = watch::channel(Arc::new(pipeline.publish(started)));
    let (reading_tx, reading_rx) = watch::channel(None);
    sensor.spawn(reading_tx);
    tokio::spawn(pipeline.run(reading_rx, snapshot_tx));

    report_store(&store, has_tokens);
    let state = AppState {
        started,
        devices,
        catheter: info,
        snapshots: snapshot_rx,
        estimates,
        robot: robot_controls,
        store: Some(Arc::new(std::sync::Mutex::new(store))),
        recorder: Some(recorder),
        session_config,
        estimator: Some(Arc::new(settings_tx)),
        haptics: Some(haptics),
        target_budget: Arc::new(std::sync::Mutex::new(app::TokenBucket::new(
            app::TARGETS_PER_S,
        ))),
        replay,
        vessels: vessels_drawn,
    };
    if let Some(addr) = args.igtl {
        if !has_tokens && !addr.ip().is_loopback() {
            return Err(format!(
                "--igtl {addr} is not a loopback address and the store holds no API tokens; \
                 create one with `cathsense token add` or serve on 127.0.0.1"
            )
            .into());
        }
        let listener = crate::igtl::bind(addr).await?;
        let bound = listener.local_addr().map_err(|e| e.to_string())?;
        tracing::info!("OpenIGTLink on {bound}");
        eprintln!("cathsense: OpenIGTLink on {bound}");
        tokio::spawn(crate::igtl::serve(listener, state.snapshots.clone()));
    }
    let app = app::router(state, &args.static_dir);
    // The one line on stdout: tests and scripts read the chosen port here.
    println!("cathsense listening on http://{local}");
    let _ = std::io::stdout().flush();
    tracing::info!(
        "console at http://{local}/ (catheter {}, EI {:.1} N*mm^2)",
        catheter.id,
        catheter.bending_stiffness_nmm2()
    );
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = socket2::SockRef::from(&*tcp).set_send_buffer_size(SEND_BUFFER_BYTES) {
            tracing::warn!("cannot bound a connection's send buffer: {e}");
        }
    });
    axum::serve(
        listener,
        app.into_make_service_with_connect_info::<std::net::SocketAddr>(),
    )
    .with_graceful_shutdown(shutdown_signal())
    .await
    .map_err(|e| format!("server failed: {e}").into())
}

/// The session store `--store` names (or the default), open, and whether it
/// holds API tokens; refuses a non-loopback `--addr` while it holds none.
fn open_store(args: &ServeArgs) -> crate::error::Result<(crate::store::Store, bool)> {
    let path = super::token::store_path(args.store.clone())?;
    let store = crate::store::Store::open(&path).map_err(|e| e.to_string())?;
    let has_tokens = store.has_tokens().map_err(|e| e.to_string())?;
    if !has_tokens && !args.addr.ip().is_loopback() {
        return Err(format!(
            "--addr {} is not a loopback address and {} holds no API tokens: anyone who \
             reaches the port could move the robot; create one with `cathsense token add \
             --role operator --name NAME --store {}`, or serve on 127.0.0.1",
            args.addr,
            path.display(),
            path.display()
        )
        .into());
    }
    Ok((store, has_tokens))
}

/// Says where the store is and who may call the API.
fn report_store(store: &crate::store::Store, has_tokens: bool) {
    eprintln!("cathsense: store {}", store.path().display());
    if !has_tokens {
        eprintln!(
            "cathsense: no API tokens: accepting loopback clients only \
             (`cathsense token add` creates one)"
        );
    }
}

pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = terminate => {}
    }
    tracing::info!("shutting down");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rig_lends_the_live_estimator_its_phantom_friction() {
        assert_eq!(live_friction(None, true), 0.28);
        assert_eq!(live_friction(None, false), 0.0);
        assert_eq!(live_friction(Some(0.04), true), 0.04);
        assert_eq!(live_friction(Some(0.0), true), 0.0);
    }
}
