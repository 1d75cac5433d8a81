//! `cathsense estimate`: frames in, force estimates out, one JSON line per
//! frame (sign conventions in docs/formats.md and `estimators::estimate`).

use crate::args::{parse_friction, parse_tip_curve, PortArgs};
use crate::estimate_fields::EstimateFields;
use crate::inputs;
use clap::Args;
use devices::input::Frame;
use estimators::estimate::balance::BalanceOptions;
use estimators::estimate::frame_path::FramePath;
use estimators::estimate::icord_published::{self, PublishedIcordOptions};
use estimators::estimate::ifem_published::{self, PublishedIfemOptions};
use estimators::estimate::safe_output::{OutputState, SafeForce};
use estimators::estimate::session::{PortSource, Session, SessionMethod};
use estimators::estimate::{steerable, Contact, ForceEstimate};
use estimators::shape::{self, FitOptions};
use nalgebra::{Vector2, Vector3};
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct EstimateArgs {
    /// Estimator: balance (the moment balance along the rod, the default),
    /// icord (thesis Ch. 4 made well posed: Gaussian loads, the balance
    /// along the whole rod, parallel particle swarms over the loci), ifem
    /// (thesis Ch. 3: the nonlinear beam FEM inverted by Gauss-Newton) or
    /// steerable (tip force of a tendon-driven section from its tip position,
    /// thesis Ch. 5; needs each frame's tip_moment); icord-published (Ch. 4
    /// as printed: a labelled reproduction, degenerate) and
    /// ifem-published (Ch. 3's particle swarm: a labelled reproduction,
    /// minutes per frame). A frame's tip_moment (N*mm) acts
    /// about the bending-plane normal d1(0) x (tip - port): positive bends
    /// the catheter the way it is bent.
    #[arg(long, value_enum, default_value_t = Method::Balance, value_name = "METHOD")]
    pub method: Method,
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
    /// on every frame after (a port that jumps restarts the pool). A
    /// pre-curved tip (`--tip-curve`) is measured against the fit 5 mm past
    /// the port and gives the pool nothing: read with the port free. Off by
    /// default: the port must not move.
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
    /// A `simulate` run: estimates DIR/frames.jsonl with what the live
    /// pipeline knows on the rig (the catheter, its tip curve and the
    /// declared friction of the catheter and phantom pair, from
    /// DIR/run.json), never the run's truth.
    #[arg(
        long,
        value_name = "DIR",
        conflicts_with_all = ["input", "catheter", "tip_curve", "friction"]
    )]
    pub run: Option<std::path::PathBuf>,
    /// A registered vessel model (balance): the phantom's tube-network JSON
    /// (`docs/formats.md`), its declared registration RMS refined from the
    /// catheter's own centerlines; contacts are then sought only where a
    /// wall is within reach, along its normal. With `--run`, DIR/vessels.json
    /// when present.
    #[arg(long, value_name = "FILE", conflicts_with = "no_vessels")]
    pub vessels: Option<std::path::PathBuf>,
    /// With `--run`: estimate without DIR/vessels.json.
    #[arg(long)]
    pub no_vessels: bool,
    /// Take the vessel model as registered (no refinement from the
    /// centerlines; its declared RMS still bounds the walls' reach).
    #[arg(long)]
    pub vessels_as_registered: bool,
}

/// What `--run DIR` takes from DIR/run.json: the catheter id, the tip curve
/// and the kinetic friction coefficient; the frames file.
fn apply_run(args: &mut EstimateArgs, dir: &std::path::Path) -> Result<(), crate::error::Error> {
    let path = dir.join("run.json");
    let name = path.display().to_string();
    let text =
        std::fs::read_to_string(&path).map_err(|e| crate::error::Error::file(&name, "read", e))?;
    let run: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{name}: malformed JSON: {e}"))?;
    let field = |pointer: &str| {
        run.pointer(pointer).ok_or_else(|| {
            format!(
                "{name}: missing {}",
                pointer.trim_start_matches('/').replace('/', ".")
            )
        })
    };
    let number = |pointer: &str| {
        field(pointer)?
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| {
                format!(
                    "{name}: {} must be a number",
                    pointer.trim_start_matches('/').replace('/', ".")
                )
            })
    };
    args.catheter = field("/catheter/id")?
        .as_str()
        .ok_or_else(|| format!("{name}: catheter.id must be a string"))?
        .to_string();
    args.tip_curve = match run.pointer("/simulation/tip_curve") {
        None | Some(serde_json::Value::Null) => None,
        Some(_) => Some(
            parse_tip_curve(&format!(
                "{},{}",
                number("/simulation/tip_curve/length_mm")?,
                number("/simulation/tip_curve/angle_deg")?
            ))
            .map_err(|e| format!("{name}: simulation.tip_curve: {e}"))?,
        ),
    };
    args.friction = parse_friction(&number("/simulation/friction/mu_kinetic")?.to_string())
        .map_err(|e| format!("{name}: simulation.friction.mu_kinetic: {e}"))?;
    args.input = dir.join("frames.jsonl").display().to_string();
    let vessels = dir.join("vessels.json");
    if !args.no_vessels && args.vessels.is_none() && vessels.exists() {
        args.vessels = Some(vessels);
    }
    Ok(())
}

/// The force estimators `estimate` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// The moment balance along the rod (the default).
    Balance,
    /// Thesis Ch. 4 made well posed.
    Icord,
    /// Thesis Ch. 4 as printed: a labelled reproduction.
    IcordPublished,
    /// Thesis Ch. 3: the beam FEM inverted by Gauss-Newton.
    Ifem,
    /// Thesis Ch. 3's particle swarm: a labelled reproduction.
    IfemPublished,
    /// Tip force of a tendon-driven section (thesis Ch. 5).
    Steerable,
}

impl Method {
    /// Whether the method estimates a frame on the calling thread alone
    /// (icord and the published methods spread their swarms over threads).
    pub fn on_one_thread(self) -> bool {
        matches!(self, Method::Balance | Method::Ifem | Method::Steerable)
    }

    /// The method's name on every output line.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Balance => "balance",
            Method::Icord => "icord",
            Method::IcordPublished => "icord-published",
            Method::Ifem => "ifem",
            Method::IfemPublished => "ifem-published",
            Method::Steerable => "steerable",
        }
    }
}

/// The label a labelled reproduction carries on every line it writes.
pub fn reproduction_note(method: &str) -> Option<&'static str> {
    match method {
        "icord-published" => Some(
            "reproduction of thesis Ch. 4 as printed: degenerate (docs/thesis.md), its force depends on the seed; not an estimate",
        ),
        "ifem-published" => Some(
            "reproduction of thesis Sec. 3.2.7: the published particle swarm (100 x 100, a 20-increment FEM per evaluation), minutes per frame on two cores; use ifem",
        ),
        _ => None,
    }
}

#[derive(Debug, Serialize)]
pub(crate) struct EstimateLine {
    t: f64,
    valid: bool,
    method: &'static str,
    #[serde(flatten)]
    estimate: EstimateFields,
    elapsed_ms: f64,
    /// Set for labelled reproductions of the thesis (the -published methods).
    #[serde(skip_serializing_if = "Option::is_none")]
    reproduction: Option<&'static str>,
    /// The frame's points were listed from the tip and read turned around.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    reversed: bool,
    rendered: RenderedLine,
}

#[derive(Debug, Serialize)]
pub(crate) struct InvalidLine {
    t: f64,
    valid: bool,
    method: &'static str,
    reason: String,
    rendered: RenderedLine,
}

/// What the live pipeline would render in the hand after this frame
/// (`estimators::estimate::safe_output`).
#[derive(Debug, Serialize)]
struct RenderedLine {
    /// N
    insertion_force: f64,
    /// N, signed
    axial_force: f64,
    /// N, 1 sigma
    uncertainty: f64,
    /// tracking, held, decaying or no_estimate
    state: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
}

impl From<SafeForce> for RenderedLine {
    fn from(f: SafeForce) -> RenderedLine {
        RenderedLine {
            insertion_force: f.insertion_force_n,
            axial_force: f.axial_force_n,
            uncertainty: f.sigma_n,
            state: f.state.as_str(),
            reason: f.reason,
        }
    }
}

fn line(
    t: f64,
    method: &'static str,
    e: &ForceEstimate,
    elapsed_ms: f64,
    reversed: bool,
    rendered: SafeForce,
) -> EstimateLine {
    EstimateLine {
        t,
        valid: true,
        method,
        estimate: EstimateFields::from(e),
        elapsed_ms,
        reproduction: reproduction_note(method),
        reversed,
        rendered: rendered.into(),
    }
}

/// The bending plane of a frame: port, unit axes e_x = d1(0) and e_y (in
/// the plane of the port tangent and the tip), and the plane normal
/// n = e_x x e_y, about which a frame's `tip_moment` acts.
struct BendingPlane {
    port: Vector3<f64>,
    e_x: Vector3<f64>,
    e_y: Vector3<f64>,
    normal: Vector3<f64>,
}

fn bending_plane(shape: &shape::Shape) -> BendingPlane {
    let port = shape.sample(0.0);
    let tip = shape.sample(1.0).position_mm;
    let e_x = port.frame.d1;
    let chord = tip - port.position_mm;
    let lateral = chord - e_x * e_x.dot(&chord);
    let e_y = if lateral.norm() > 1e-9 {
        lateral.normalize()
    } else {
        port.frame.d2
    };
    BendingPlane {
        port: port.position_mm,
        e_x,
        e_y,
        normal: e_x.cross(&e_y),
    }
}

/// `steerable` on a fitted frame: tip position in the bending plane, the
/// fitted length as the bending section, the frame's tip moment.
fn estimate_steerable(shape: &shape::Shape, ei_nmm2: f64, tip_moment_nmm: f64) -> ForceEstimate {
    let plane = bending_plane(shape);
    let tip = shape.sample(1.0).position_mm;
    let local = Vector2::new(
        (tip - plane.port).dot(&plane.e_x),
        (tip - plane.port).dot(&plane.e_y),
    );
    let e = steerable::estimate(local, shape.length_mm(), ei_nmm2, tip_moment_nmm);
    let tip_force = plane.e_x * e.tip_force_n.x + plane.e_y * e.tip_force_n.y;
    let base_force = -tip_force;
    let moment = plane.normal * tip_moment_nmm;
    ForceEstimate {
        insertion_force_n: base_force.norm(),
        axial_force_n: base_force.dot(&plane.e_x),
        base_force_n: base_force,
        base_moment_nmm: -((tip - plane.port).cross(&tip_force) + moment),
        contacts: vec![Contact {
            s: 1.0,
            position_mm: tip,
            force_n: tip_force,
        }],
        tip_force_n: tip_force,
        friction_n: Vector3::zeros(),
        residual_nmm: 0.0,
        uncertainty_n: None,
    }
}

/// One output line: an estimate or the reason there is none.
#[derive(Debug, Serialize)]
#[serde(untagged)]
pub(crate) enum OutputLine {
    Estimated(Box<EstimateLine>),
    Invalid(InvalidLine),
}

impl OutputLine {
    /// The frame's own insertion force and its 1-sigma, N, if estimated.
    pub(crate) fn estimate_n(&self) -> Option<(f64, Option<f64>)> {
        match self {
            OutputLine::Estimated(line) => {
                Some((line.estimate.insertion_force, line.estimate.uncertainty))
            }
            OutputLine::Invalid(_) => None,
        }
    }

    /// The rendered insertion force and its 1-sigma, N, unless there is no
    /// output yet.
    pub(crate) fn rendered_n(&self) -> Option<(f64, f64)> {
        let rendered = self.rendered();
        (rendered.state != OutputState::NoEstimate.as_str())
            .then_some((rendered.insertion_force, rendered.uncertainty))
    }

    /// The safe output's state after this frame (`tracking`, `held`, ...).
    pub(crate) fn rendered_state(&self) -> &'static str {
        self.rendered().state
    }

    fn rendered(&self) -> &RenderedLine {
        match self {
            OutputLine::Estimated(line) => &line.rendered,
            OutputLine::Invalid(line) => &line.rendered,
        }
    }
}

impl EstimateArgs {
    /// What `estimate --run DIR --method METHOD [--no-vessels]` stands
    /// for, resolved (said on stderr).
    pub(crate) fn for_run(
        dir: &std::path::Path,
        method: Method,
        no_vessels: bool,
    ) -> crate::error::Result<EstimateArgs> {
        let mut args = EstimateArgs {
            method,
            catheter: String::new(),
            friction: 0.0,
            pool_port: false,
            port: Default::default(),
            tip_curve: None,
            input: String::new(),
            run: Some(dir.to_path_buf()),
            vessels: None,
            no_vessels,
            vessels_as_registered: false,
        };
        resolve_run(&mut args)?;
        Ok(args)
    }
}

/// `--run DIR` resolved into the arguments it stands for (said on stderr).
pub(crate) fn resolve_run(args: &mut EstimateArgs) -> crate::error::Result<()> {
    if let Some(dir) = args.run.clone() {
        apply_run(args, &dir)?;
        eprintln!(
            "cathsense: {}: catheter {}, tip curve {}, friction {}, vessel model {}",
            dir.display(),
            args.catheter,
            args.tip_curve.map_or("none".into(), |c| format!(
                "{} mm, {} deg",
                c.length_mm, c.angle_deg
            )),
            args.friction,
            match (&args.vessels, args.vessels_as_registered) {
                (None, _) => "none".to_string(),
                (Some(path), false) => format!("{} (registration refined)", path.display()),
                (Some(path), true) => format!("{} (as registered)", path.display()),
            }
        );
    }
    Ok(())
}

/// Frames in, one output line each: the guard, the fit, the method (with
/// its session history), the plausibility check and the safe output, as
/// the live pipeline runs them.
pub(crate) struct FrameEstimator {
    method: &'static str,
    catheter: estimators::catheter::Catheter,
    ei_nmm2: f64,
    session: Session,
    path: FramePath,
    port_settled: bool,
}

impl FrameEstimator {
    pub(crate) fn new(args: &EstimateArgs) -> crate::error::Result<FrameEstimator> {
        let vessels = args
            .vessels
            .as_deref()
            .map(inputs::load_vessels)
            .transpose()?;
        FrameEstimator::with_vessels(args, vessels)
    }

    /// [`FrameEstimator::new`] with the vessel model given, not read from
    /// `args.vessels` (a recorded session carries its own).
    pub(crate) fn with_vessels(
        args: &EstimateArgs,
        vessels: Option<estimators::vessels::VesselTree>,
    ) -> crate::error::Result<FrameEstimator> {
        let method = args.method.as_str();
        let catheter = inputs::load_catheter(&args.catheter)?;
        let options = BalanceOptions::new(
            catheter.bending_stiffness_nmm2(),
            catheter.stiffness_rel_uncertainty,
        );
        let session_method = match method {
            "icord" => SessionMethod::Icord,
            "ifem" => SessionMethod::Ifem,
            _ => SessionMethod::Balance,
        };
        let mut session = Session::new(session_method, options.ei_nmm2, options.ei_rel_uncertainty);
        session.friction_mu = (args.friction > 0.0).then_some(args.friction);
        session.port_source = match args.port.prior() {
            Some(prior) => PortSource::Calibrated(prior),
            None if args.pool_port => PortSource::Pooled,
            None => PortSource::Free,
        };
        session.tip_curve = args.tip_curve;
        session.anatomy = vessels.map(|tree| {
            estimators::estimate::anatomy::Anatomy::declared(
                tree,
                0.5 * catheter.outer_diameter_mm,
                !args.vessels_as_registered,
            )
        });
        Ok(FrameEstimator {
            method,
            catheter,
            ei_nmm2: options.ei_nmm2,
            session,
            path: FramePath::new(),
            port_settled: false,
        })
    }

    pub(crate) fn frame(&mut self, frame: &Frame) -> OutputLine {
        let started = Instant::now();
        let fit_options = FitOptions {
            inserted_length_mm: frame.inserted_length_mm,
            min_bend_radius_mm: Some(self.catheter.outer_diameter_mm),
            ..FitOptions::default()
        };
        let fitted = self.path.fit(frame.t_s, &frame.points_mm, fit_options);
        let reversed = fitted.as_ref().is_ok_and(|f| f.reversed);
        let estimate = fitted.and_then(|f| self.estimate(frame, &f.shape));
        let turned_n = self.session.take_friction_turn_n();
        let (estimate, rendered) = self.path.finish(frame.t_s, estimate, turned_n);
        let elapsed_ms = started.elapsed().as_secs_f64() * 1e3;
        match estimate {
            Ok(estimate) => {
                report_port_pool(&self.session, frame.t_s, &mut self.port_settled);
                OutputLine::Estimated(Box::new(line(
                    frame.t_s,
                    self.method,
                    &estimate,
                    elapsed_ms,
                    reversed,
                    rendered,
                )))
            }
            Err(reason) => OutputLine::Invalid(InvalidLine {
                t: frame.t_s,
                valid: false,
                method: self.method,
                reason,
                rendered: rendered.into(),
            }),
        }
    }

    /// The method's estimate on the frame's fitted `shape`.
    fn estimate(&mut self, frame: &Frame, shape: &shape::Shape) -> Result<ForceEstimate, String> {
        let ei_nmm2 = self.ei_nmm2;
        Ok(match (self.method, frame.tip_moment_nmm) {
            ("steerable", None) => {
                return Err("steerable needs the frame's tip_moment (N*mm)".into())
            }
            ("steerable", Some(m)) => estimate_steerable(shape, ei_nmm2, m),
            ("icord-published", _) => {
                icord_published::estimate(shape, &PublishedIcordOptions::new(ei_nmm2))
            }
            ("ifem-published", _) => {
                ifem_published::estimate(shape, &PublishedIfemOptions::new(ei_nmm2))
            }
            // balance, icord, ifem: with their history.
            (_, tip_moment) => {
                if let Some(reason) = self.session.refusal() {
                    return Err(reason);
                }
                self.session.estimate(
                    shape,
                    frame.t_s,
                    tip_moment.map(|m| bending_plane(shape).normal * m),
                    frame.inserted_length_mm,
                )
            }
        })
    }
}

pub fn run(mut args: EstimateArgs) -> crate::error::Result<()> {
    resolve_run(&mut args)?;
    let method = args.method.as_str();
    if let Some(note) = reproduction_note(method) {
        eprintln!("cathsense: {method}: {note}");
    }
    if args.pool_port && args.tip_curve.is_some() && method == "balance" {
        eprintln!(
            "cathsense: --pool-port: a pre-curved tip is measured against the fit {} mm past the \
             port, its frames give the pool nothing: they are read with the port free",
            estimators::estimate::balance::FIT_END_MM
        );
    }
    let mut estimator = FrameEstimator::new(&args)?;
    inputs::stream_frames(&args.input, |frame| estimator.frame(frame))?;
    if let Some(anatomy) = &estimator.session.anatomy {
        let (t, w) = anatomy.correction();
        eprintln!(
            "cathsense: vessel model: registration corrected by ({:.2}, {:.2}, {:.2}) mm and \
             {:.2} deg about the port; {}",
            t.x,
            t.y,
            t.z,
            w.norm().to_degrees(),
            if anatomy.plausible() {
                "consistent with the images"
            } else {
                "not consistent with the images: not used"
            }
        );
    }
    Ok(())
}

/// Says on stderr when a pooled port settles (its pose, and from when it
/// holds balance) and when the port moved and pooling starts again.
fn report_port_pool(session: &Session, t_s: f64, settled: &mut bool) {
    match (session.port_prior(), *settled) {
        (Some(prior), false) => {
            let (p, d) = (prior.position_mm, prior.tangent);
            eprintln!(
                "cathsense: port pooled over {} frames at t = {t_s:.3} s: position ({:.3}, {:.3}, {:.3}) mm +- {:.3} mm, \
                 tangent ({:.4}, {:.4}, {:.4}) +- {:.4} rad; a prior from the next frame on",
                session.port_frames(),
                p.x,
                p.y,
                p.z,
                prior.position_sd_mm,
                d.x,
                d.y,
                d.z,
                prior.tangent_sd_rad
            );
            *settled = true;
        }
        (None, true) => {
            eprintln!("cathsense: the port moved at t = {t_s:.3} s: pooling its pose again");
            *settled = false;
        }
        _ => {}
    }
}
