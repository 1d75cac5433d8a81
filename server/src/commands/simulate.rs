//! `cathsense simulate`: run a scenario on the simulated rig and write what
//! the bench would have recorded: frames through the real stereo pipeline
//! (rendered images -> segmentation -> triangulation), the rig's ground
//! truth, the reference sensor, optionally the images, a run description
//! and a plot of the force trace.

use crate::args::Scenario;
use crate::inputs::load_catheter;
use clap::Args;
use nalgebra::Vector3;
use opencv::core::Vector;
use serde_json::json;
use sim::rig::cameras::RigCameras;
use sim::rig::catheter_sim::{Friction, SimState};
use sim::rig::phantom;
use sim::rig::plugin::RigSettings;
use sim::rig::registration::{self, RegistrationError};
use sim::rig::scenario::RunFrame;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::Path;
use std::path::PathBuf;
use std::time::Instant;

/// The phantom's surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PhantomFriction {
    /// Dry silicone, the thesis's phantom.
    Dry,
    /// Wetted with blood-mimicking fluid.
    Wet,
}

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Target: lsa (left subclavian), bca (brachiocephalic) or aa
    /// (ascending aorta).
    #[arg(long, value_enum, value_name = "ID")]
    pub scenario: Scenario,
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
    /// Segment with each centre refined on a window symmetric about it,
    /// free of the pull to the pixel grid (not yet the default: see
    /// docs/validation-diagnoses.md).
    #[arg(long)]
    pub symmetric_recentring: bool,
    /// Image size of both cameras, pixels.
    #[arg(long, default_value = "1920x1080", value_name = "WxH", value_parser = crate::args::parse_image_size)]
    pub size: (u32, u32),
    /// Capture skew of the right camera (unsynchronised USB cameras), ms.
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    pub skew_ms: f64,
    /// Shutter time as a fraction of the frame interval: the catheter's
    /// motion during it blurs the images (0: none).
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub exposure: f64,
    /// Phantom friction: dry (the thesis's phantom) or wet.
    #[arg(long, value_enum, default_value_t = PhantomFriction::Dry)]
    pub friction: PhantomFriction,
    /// Catheter: a built-in id or a catheter JSON file.
    #[arg(long, default_value = "runway-6fr", value_name = "ID|FILE")]
    pub catheter: String,
    /// Phantom: the built-in thesis-aorta or a phantom JSON file.
    #[arg(long, default_value = "thesis-aorta", value_name = "ID|FILE")]
    pub phantom: String,
    /// Registration error of the vessel model written as vessels.json,
    /// "MM,DEG": RMS translation and RMS rotation about the port, drawn per
    /// seed (run.json records the draw) [default: 1,1].
    #[arg(long, value_name = "MM,DEG", value_parser = parse_registration_error)]
    pub registration_error: Option<(f64, f64)>,
    /// Output directory (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

pub fn run(args: SimulateArgs) -> crate::error::Result<()> {
    if !(0.0..=1.0).contains(&args.exposure) {
        return Err(format!(
            "--exposure: {} is outside [0, 1] frame intervals",
            args.exposure
        )
        .into());
    }
    if !(0.0..=1e3).contains(&(args.skew_ms * args.rate)) {
        return Err(format!(
            "--skew-ms: {} ms must be between 0 and one frame interval",
            args.skew_ms
        )
        .into());
    }
    if !(args.rate > 0.0 && args.rate <= 240.0) {
        return Err(format!("--rate: {} Hz is outside (0, 240] Hz", args.rate).into());
    }
    if args.duration.is_nan() || args.duration <= 0.0 {
        return Err(format!("--duration: {} s must be positive", args.duration).into());
    }
    let (width, height) = args.size;
    let friction = match args.friction {
        PhantomFriction::Dry => Friction::DRY,
        PhantomFriction::Wet => Friction::WET,
    };
    let catheter = load_catheter(&args.catheter)?;
    let phantom = std::sync::Arc::new(phantom::load(&args.phantom).map_err(|e| e.to_string())?);
    let mut settings = RigSettings::new(args.scenario.as_str(), catheter.clone())?;
    settings.friction = friction;
    settings.rate_hz = args.rate;
    let config = settings.sim_config();
    let out = &args.out;
    fs::create_dir_all(out).map_err(|e| format!("--out {}: {e}", out.display()))?;
    if args.images {
        fs::create_dir_all(out.join("images")).map_err(|e| format!("--out: {e}"))?;
    }
    let mut scenario = settings.scenario_run(&phantom, args.seed)?;
    let cameras = RigCameras::new(&phantom, width, height, args.seed).map_err(|e| e.to_string())?;
    let mut sensor = cameras.sensor().map_err(|e| e.to_string())?;
    sensor.params.symmetric_recentring = args.symmetric_recentring;

    let create = |name: &str| -> Result<BufWriter<File>, String> {
        File::create(out.join(name))
            .map(BufWriter::new)
            .map_err(|e| format!("{}: {e}", out.join(name).display()))
    };
    let mut frames_out = create("frames.jsonl")?;
    let mut truth_out = create("truth.jsonl")?;
    let mut reference_out = create("reference.jsonl")?;
    let total_frames = (args.duration * args.rate).ceil() as usize;
    let progress = crate::progress::Progress::new("simulate", total_frames as u64, "frames");
    let mut trace = Vec::new();
    let mut failures: Vec<String> = Vec::new();
    let mut sim_ms = Vec::new();
    let mut pipeline_ms = Vec::new();
    let mut previous: Option<Vec<Vector3<f64>>> = None;
    let mut written = 0usize;
    let mut hold_frames = 0usize;
    for k in 0..total_frames {
        let started = Instant::now();
        let frame = scenario
            .next_frame()
            .map_err(|e| format!("frame {k}: {e}"))?;
        sim_ms.push(started.elapsed().as_secs_f64() * 1e3);
        let started = Instant::now();
        // Each camera integrates its shutter time (motion blur) and the right
        // one captures `skew_ms` early (unsynchronised cameras).
        let current = &frame.state.centerline_mm;
        let at = |frames_back: f64| between(previous.as_deref(), current, frames_back);
        let samples = |offset: f64| -> Vec<Vec<Vector3<f64>>> {
            let n = if args.exposure > 0.0 { 4 } else { 1 };
            (0..n)
                .map(|j| at(offset + args.exposure * j as f64 / (n.max(2) - 1) as f64))
                .collect()
        };
        let left_samples = samples(0.0);
        let right_samples = samples(args.skew_ms * 1e-3 * args.rate);
        let left_refs: Vec<&[Vector3<f64>]> = left_samples.iter().map(|c| c.as_slice()).collect();
        let right_refs: Vec<&[Vector3<f64>]> = right_samples.iter().map(|c| c.as_slice()).collect();
        let pair = cameras
            .render_exposure(
                frame.t_s,
                &left_refs,
                &right_refs,
                catheter.outer_diameter_mm,
                args.seed.wrapping_mul(1_000_003).wrapping_add(k as u64),
            )
            .map_err(|e| e.to_string())?;
        if args.images {
            for (name, image) in [("left", &pair.left), ("right", &pair.right)] {
                let path = out.join("images").join(format!("{name}_{k:05}.png"));
                opencv::imgcodecs::imwrite(path.as_path(), image, &Vector::new())
                    .map_err(|e| format!("{}: {e}", path.display()))?;
            }
        }
        match sensor.frame(&pair) {
            Ok(mut sensed) => {
                sensed.inserted_length_mm = Some(frame.robot.insertion_mm);
                let line = json!({
                    "t": round6(frame.t_s),
                    "points": sensed.points_mm.iter().map(|p| p.map(round4)).collect::<Vec<_>>(),
                    "inserted_length": round4(frame.robot.insertion_mm),
                });
                writeln!(frames_out, "{line}").map_err(|e| e.to_string())?;
                written += 1;
            }
            Err(e) => failures.push(format!("t {:.3} s: {e}", frame.t_s)),
        }
        pipeline_ms.push(started.elapsed().as_secs_f64() * 1e3);
        let mut truth = truth_line(&frame);
        if args.truth_centerline {
            truth["centerline"] = frame
                .state
                .centerline_mm
                .iter()
                .map(|p| vec![round4(p.x), round4(p.y), round4(p.z)])
                .collect::<Vec<_>>()
                .into();
        }
        writeln!(truth_out, "{truth}").map_err(|e| e.to_string())?;
        writeln!(
            reference_out,
            "{}",
            json!({
                "t": round6(frame.t_s),
                "force": frame.reference_n.map(round4).as_slice(),
                "force_magnitude": round4(frame.reference_n.norm()),
                "sensor": "ATI Mini40 (simulated: 0.005 N noise, 0.01 N resolution)",
            })
        )
        .map_err(|e| e.to_string())?;
        trace.push((
            frame.t_s,
            frame.state.base_force_n.norm(),
            frame.reference_n.norm(),
        ));
        previous = Some(frame.state.centerline_mm.clone());
        progress.set_message(format!(
            "t {:.1} s, inserted {:.1} mm, force {:.2} N",
            frame.t_s,
            frame.state.inserted_mm,
            frame.state.base_force_n.norm()
        ));
        progress.set_position(k as u64 + 1);
        if scenario.operator.arrived() {
            hold_frames += 1;
            // Hold at the target for one second, then stop.
            if hold_frames as f64 >= args.rate {
                break;
            }
        }
    }
    progress.finish();
    for w in [&mut frames_out, &mut truth_out, &mut reference_out] {
        w.flush().map_err(|e| e.to_string())?;
    }
    let plot_name = "force_trace.svg";
    plot_trace(&out.join(plot_name), &trace, args.scenario.as_str())?;
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        json!({"median": round4(percentile(v, 0.5)), "p95": round4(percentile(v, 0.95))})
    };
    let forces: Vec<f64> = trace.iter().map(|t| t.1).collect();
    let (translation_rms_mm, rotation_rms_deg) = args.registration_error.unwrap_or((
        registration::DEFAULT_TRANSLATION_RMS_MM,
        registration::DEFAULT_ROTATION_RMS_DEG,
    ));
    let registration = RegistrationError::draw(args.seed, translation_rms_mm, rotation_rms_deg);
    let run = json!({
        "scenario": args.scenario.as_str(),
        "target": scenario.operator.target.label,
        "seed": args.seed,
        "rate_hz": args.rate,
        "duration_s": round4(trace.last().map(|t| t.0).unwrap_or(0.0)),
        "arrived": scenario.operator.arrived(),
        "retries": scenario.operator.retries,
        "frames": trace.len(),
        "frames_written": written,
        "frames_failed": failures.len(),
        "failures": failures.iter().take(20).collect::<Vec<_>>(),
        "phantom": {"name": phantom.spec.name, "description": phantom.spec.description, "frame": phantom.spec.frame, "sources": phantom.spec.sources, "port": {"position_mm": phantom.port_mm.as_slice(), "direction": phantom.port_direction.normalize().as_slice()}},
        "catheter": catheter,
        "simulation": config,
        "cameras": {
            "left": cameras.left, "right": cameras.right,
            "psi": cameras.psi,
            "ports_px": cameras.ports_px,
            "skew_ms": args.skew_ms,
            "exposure_frames": args.exposure,
            "images": args.images,
            "symmetric_recentring": args.symmetric_recentring,
        },
        "insertion_force_n": {"mean": round4(mean(&forces)), "max": round4(forces.iter().cloned().fold(0.0, f64::max))},
        "sim_ms_per_frame": stats(&mut sim_ms),
        "render_and_stereo_ms_per_frame": stats(&mut pipeline_ms),
        "registration": registration,
        "files": {"frames": "frames.jsonl", "truth": "truth.jsonl", "reference": "reference.jsonl", "plot": plot_name, "vessels": "vessels.json"},
    });
    // The vessel model a lab would have: the phantom as registered, never
    // the exact one.
    fs::write(
        out.join("vessels.json"),
        serde_json::to_string_pretty(&registration.registered(&phantom.spec))
            .map_err(|e| e.to_string())?,
    )
    .map_err(|e| crate::error::Error::file(out.join("vessels.json").display(), "write", e))?;
    fs::write(
        out.join("run.json"),
        serde_json::to_string_pretty(&run).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    if !failures.is_empty() {
        eprintln!(
            "warning: the stereo pipeline failed on {} of {} frames (see run.json)",
            failures.len(),
            trace.len()
        );
    }
    println!(
        "{}",
        serde_json::to_string(&run["insertion_force_n"]).unwrap_or_default()
    );
    Ok(())
}

fn truth_line(frame: &RunFrame) -> serde_json::Value {
    let s: &SimState = &frame.state;
    json!({
        "t": round6(frame.t_s),
        "insertion_force": round6(s.base_force_n.norm()),
        "base_force": s.base_force_n.map(round6).as_slice(),
        "axial_force": round6(s.axial_force_n),
        "base_moment": s.base_moment_nmm.map(round6).as_slice(),
        "phantom_force": s.phantom_force_n.map(round6).as_slice(),
        "contacts": s.contacts.iter().map(|c| json!({
            "s": round6(c.s),
            "position": c.position_mm.map(round4),
            "force": c.force_n.map(round6),
            "friction": c.friction_n.map(round6),
            "length_mm": c.length_mm,
            "slipping": c.slipping,
        })).collect::<Vec<_>>(),
        "robot": {
            "insertion_mm": round4(frame.robot.insertion_mm),
            "rotation_deg": round4(frame.robot.rotation_deg),
            "commanded_insertion_mm": round4(frame.command.insertion_mm),
            "commanded_rotation_deg": round4(frame.command.rotation_deg),
        },
        "tip": s.centerline_mm.last().map(|p| p.map(round4)).map(|p| vec![p.x, p.y, p.z]),
        "converged": s.converged,
        "residual_n": s.residual_n,
    })
}

/// The centerline `frames_back` frames before the current one (linear
/// between the previous and the current frame when their node counts match;
/// else the current one).
fn between(
    previous: Option<&[Vector3<f64>]>,
    current: &[Vector3<f64>],
    frames_back: f64,
) -> Vec<Vector3<f64>> {
    match previous {
        Some(previous) if frames_back > 0.0 && previous.len() == current.len() => {
            let f = frames_back.min(1.0);
            current
                .iter()
                .zip(previous)
                .map(|(c, p)| c + (p - c) * f)
                .collect()
        }
        _ => current.to_vec(),
    }
}

/// "MM,DEG": a registration error's RMS translation (mm) and rotation
/// (deg), each finite and >= 0.
fn parse_registration_error(text: &str) -> Result<(f64, f64), String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [mm, deg] = parts.as_slice() else {
        return Err(format!("expected MM,DEG (e.g. 1,1), got `{text}`"));
    };
    let number = |name: &str, v: &str| -> Result<f64, String> {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| format!("{name} `{v}` must be a number >= 0"))
    };
    Ok((number("MM", mm)?, number("DEG", deg)?))
}

fn round4(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Insertion force (truth) and the reference sensor over time, N vs s,
/// as SVG.
fn plot_trace(path: &Path, trace: &[(f64, f64, f64)], scenario: &str) -> Result<(), String> {
    use crate::plots::{force_over_time, Line};
    use plotters::style::RGBColor;
    let line = |label: &str, pick: fn(&(f64, f64, f64)) -> f64, color| Line {
        label: label.to_string(),
        points: trace.iter().map(|t| (t.0, pick(t))).collect(),
        color,
        width: 2,
        faint: false,
    };
    let svg = force_over_time(
        &format!("Simulated cannulation ({scenario})"),
        &[
            line(
                "insertion force |n0| (truth)",
                |t| t.1,
                RGBColor(200, 60, 60),
            ),
            line("reference sensor (Mini40)", |t| t.2, RGBColor(60, 120, 220)),
        ],
        (1200, 500),
    )?;
    fs::write(path, svg).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}
