//! The live pipeline: shape-sensor readings in, fitted shapes, force
//! estimates (`balance` by default, `icord` or `ifem` with `serve
//! --estimator`) and snapshots out. The fit and the estimate run on the
//! pipeline task; readings are latest-only, so a slower estimator skips
//! frames rather than falling behind.
//!
//! Readings arrive latest-only (a `watch` channel): when a step is slow the
//! pipeline works on the newest frame and drops the ones in between. Each
//! snapshot is serialised once and published latest-only too, so every
//! websocket client sends the newest JSON text without re-encoding it and a
//! slow client skips snapshots without holding anyone back.

use crate::store::sessions::FrameRow;
use axum::extract::ws::Utf8Bytes;
use devices::health::DeviceHealth;
use devices::input::Frame;
use devices::micarp::rotation::AngleSample;
use devices::replay::Reading;
use estimators::estimate::frame_path::FramePath;
use estimators::estimate::safe_output::OutputState;
use estimators::estimate::session::{Session, SessionMethod};
use estimators::estimate::ForceEstimate;
use estimators::shape::{FitOptions, Shape};
use protocol::{
    CatheterInfo, DeviceState, EstimateStatus, FittedShape, ForceSample, ForceSeries, ForceSource,
    RobotSnapshot, ShapeSnapshot, Snapshot, Topics, WristState, FITTED_SAMPLES, FORCE_WINDOW_S,
    STREAM_SCHEMA_VERSION,
};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// A reference reading older than this is not paired with a frame.
const EXTERNAL_REFERENCE_MAX_AGE: Duration = Duration::from_millis(200);

/// Without new frames, device states are still republished this often.
const IDLE_PUBLISH_INTERVAL: Duration = Duration::from_millis(500);

/// A snapshot as sent on the wire: encoded once per variant (the topics
/// a client chose, the force window or its increment), shared by every
/// client that asks for the same.
#[derive(Debug)]
pub struct Published {
    pub seq: u64,
    /// The snapshot itself, for streams in other formats (Foxglove); None
    /// before the first.
    pub snapshot: Option<Snapshot>,
    /// The newest force sample's time per series of snapshot `seq - 1`:
    /// where this one's increment starts.
    previous_newest_s: Vec<(String, f64)>,
    variants: std::sync::Mutex<Vec<(Topics, bool, Utf8Bytes)>>,
}

impl Published {
    pub fn new(
        seq: u64,
        snapshot: Option<Snapshot>,
        previous_newest_s: Vec<(String, f64)>,
    ) -> Published {
        Published {
            seq,
            snapshot,
            previous_newest_s,
            variants: std::sync::Mutex::new(Vec::new()),
        }
    }

    /// The JSON text for a client subscribed to `topics`: with the forces
    /// since snapshot `seq - 1` when `increment` (the client has it), else
    /// the whole window. Numbers are rounded to what they mean on a
    /// display (see [`round_for_wire`]).
    pub fn encoded(&self, topics: Topics, increment: bool) -> Utf8Bytes {
        let Some(snapshot) = &self.snapshot else {
            return Utf8Bytes::from_static("{}");
        };
        let mut variants = self.variants.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, _, text)) = variants.iter().find(|v| v.0 == topics && v.1 == increment) {
            return text.clone();
        }
        let mut wire = snapshot.for_topics(topics);
        if increment {
            wire.forces_since(&self.previous_newest_s);
        }
        round_for_wire(&mut wire);
        let text = Utf8Bytes::from(
            serde_json::to_string(&wire)
                .expect("snapshots contain only finite numbers and strings"),
        );
        variants.push((topics, increment, text.clone()));
        text
    }
}

/// Positions to 0.01 mm (the points' noise is tens of times that),
/// curvature to 1e-6 / mm, forces to 0.1 mN, times to 1 ms, device rates
/// to 0.01 Hz and ages to 0.1 ms: a third of the text of full-precision
/// numbers, nothing a display or a client's statistics can see.
fn round_for_wire(snapshot: &mut Snapshot) {
    // x * per_unit rounded, divided back: the nearest double to the
    // decimal, which JSON prints as that decimal.
    let round = |x: &mut f64, per_unit: f64| *x = (*x * per_unit).round() / per_unit;
    let point = |p: &mut [f64; 3]| p.iter_mut().for_each(|x| round(x, 100.0));
    if let Some(shape) = &mut snapshot.shape {
        shape.centerline_mm.iter_mut().for_each(point);
        if let Some(fit) = &mut shape.fit {
            fit.centerline_mm.iter_mut().for_each(point);
            fit.curvature_per_mm.iter_mut().for_each(|k| round(k, 1e6));
        }
    }
    for series in &mut snapshot.forces {
        for sample in &mut series.samples {
            round(&mut sample.t_s, 1e3);
            round(&mut sample.insertion_force_n, 1e4);
            round(&mut sample.axial_force_n, 1e4);
            if let Some(sigma) = &mut sample.sigma_n {
                round(sigma, 1e4);
            }
        }
    }
    for contact in &mut snapshot.contacts {
        point(&mut contact.position_mm);
        contact.force_n.iter_mut().for_each(|f| round(f, 1e4));
        round(&mut contact.s, 1e4);
    }
    for device in &mut snapshot.devices {
        if let Some(rate) = &mut device.sample_rate_hz {
            round(rate, 100.0);
        }
        if let Some(age) = &mut device.last_sample_age_ms {
            round(age, 10.0);
        }
    }
}

/// The devices every snapshot and health report lists.
#[derive(Debug, Clone)]
pub struct DeviceRegistry {
    devices: Arc<Vec<Arc<DeviceHealth>>>,
}

impl DeviceRegistry {
    pub fn new(devices: Vec<Arc<DeviceHealth>>) -> DeviceRegistry {
        DeviceRegistry {
            devices: Arc::new(devices),
        }
    }

    pub fn states(&self, now: Instant) -> Vec<DeviceState> {
        self.devices.iter().map(|d| d.state(now)).collect()
    }
}

/// The estimators `serve` can run live (the published reproductions cost
/// too much per frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LiveEstimator {
    Balance,
    Icord,
    Ifem,
}

impl LiveEstimator {
    /// The estimator called `name` (`balance`, `icord`, `ifem`).
    pub fn parse(name: &str) -> Option<LiveEstimator> {
        [
            LiveEstimator::Balance,
            LiveEstimator::Icord,
            LiveEstimator::Ifem,
        ]
        .into_iter()
        .find(|e| e.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            LiveEstimator::Balance => "balance",
            LiveEstimator::Icord => "icord",
            LiveEstimator::Ifem => "ifem",
        }
    }

    fn method(self) -> SessionMethod {
        match self {
            LiveEstimator::Balance => SessionMethod::Balance,
            LiveEstimator::Icord => SessionMethod::Icord,
            LiveEstimator::Ifem => SessionMethod::Ifem,
        }
    }

    /// The id of its series when it runs for comparison (not the live
    /// series' id: a client's window may still hold that one).
    fn comparison_id(self) -> &'static str {
        match self {
            LiveEstimator::Balance => "compare:balance",
            LiveEstimator::Icord => "compare:icord",
            LiveEstimator::Ifem => "compare:ifem",
        }
    }

    fn label(self) -> &'static str {
        match self {
            LiveEstimator::Balance => "balance estimate (from the image shape)",
            LiveEstimator::Icord => "icord estimate (from the image shape)",
            LiveEstimator::Ifem => "ifem estimate (from the image shape)",
        }
    }
}

/// A second method on the same fitted frames, with its own history and
/// safe output (what the hand would feel with it), for the console's plot.
#[derive(Debug)]
struct Comparison {
    estimator: LiveEstimator,
    session: Session,
    path: FramePath,
    series: WindowedSeries,
    /// This frame's estimate, until the live one's is finished.
    pending: Option<Result<ForceEstimate, String>>,
}

impl Comparison {
    /// `estimator` with what the live session assumes (catheter, friction,
    /// tip curve, port), without the vessel model.
    fn new(estimator: LiveEstimator, live: &Session) -> Comparison {
        let mut session = Session::new(
            estimator.method(),
            live.balance.ei_nmm2,
            live.balance.ei_rel_uncertainty,
        );
        session.friction_mu = live.friction_mu;
        session.tip_curve = live.tip_curve;
        session.port_source = live.port_source;
        Comparison {
            estimator,
            session,
            path: FramePath::new(),
            series: WindowedSeries {
                id: estimator.comparison_id(),
                label: estimator.label(),
                source: ForceSource::Comparison,
                samples: VecDeque::new(),
            },
            pending: None,
        }
    }
}

/// A time series kept to the last [`FORCE_WINDOW_S`] seconds.
#[derive(Debug)]
struct WindowedSeries {
    id: &'static str,
    label: &'static str,
    source: ForceSource,
    samples: VecDeque<ForceSample>,
}

impl WindowedSeries {
    fn push(&mut self, sample: ForceSample) {
        self.samples.push_back(sample);
        while self
            .samples
            .front()
            .is_some_and(|s| sample.t_s - s.t_s > FORCE_WINDOW_S)
        {
            self.samples.pop_front();
        }
    }

    fn to_wire(&self) -> ForceSeries {
        ForceSeries {
            id: self.id.into(),
            label: self.label.into(),
            source: self.source,
            samples: self.samples.iter().copied().collect(),
        }
    }
}

/// Builds snapshots from readings; all state of the live pipeline.
#[derive(Debug)]
pub struct Pipeline {
    started: Instant,
    seq: u64,
    /// The last published snapshot's newest force sample per series.
    published_newest_s: Vec<(String, f64)>,
    catheter: CatheterInfo,
    devices: DeviceRegistry,
    shape: Option<ShapeSnapshot>,
    reference: WindowedSeries,
    /// Insertion force estimated from each fitted frame (by `estimator`).
    estimate: WindowedSeries,
    /// The live estimator (balance by default, icord or ifem) with its
    /// history (friction from the previous frame).
    session: Session,
    /// The wrist sensor's newest sample, when a MiCarp plugin runs.
    wrist: Option<watch::Receiver<Option<AngleSample>>>,
    /// A reference force sensor of its own (Net F/T, CSV), with its label.
    external_reference: Option<(
        &'static str,
        watch::Receiver<Option<devices::reference::netft::ForceReading>>,
    )>,
    /// The patient robot (the rig's or `--robot`), shown in every snapshot;
    /// its encoder gives the inserted length of frames that carry none.
    robot: Option<devices::robot::controls::RobotControls>,
    /// Each frame's estimate, for whatever acts on it ([`crate::actuation`]).
    estimates: watch::Sender<Option<LiveEstimate>>,
    /// Admission, the fit's warm start, plausibility and the safe output
    /// (gated, held, decayed) of every frame.
    path: FramePath,
    /// The session recording, when the server has a store.
    recorder: Option<crate::recorder::Recorder>,
    /// Settings changed over the API (`PUT /api/v1/estimator`), applied
    /// before the next frame.
    settings: Option<watch::Receiver<protocol::EstimatorSettings>>,
    /// The vessel model while the API has it switched off.
    parked_anatomy: Option<estimators::estimate::anatomy::Anatomy>,
    /// The replay the frames come from, when they are not live.
    replay: Option<Replay>,
    /// The newest frame's stage times and when its images were captured.
    timing: Option<(protocol::StageTiming, Instant)>,
    /// The newest frame's estimated contacts.
    contacts: Vec<protocol::ContactState>,
    /// A second method for comparison, when one is asked for.
    comparison: Option<Comparison>,
    /// Camera previews not yet in a snapshot (the next one carries them).
    previews: Option<Arc<Vec<protocol::CameraPreview>>>,
    /// Readers of the haptic devices' newest state, recorded beside frames.
    haptic_samplers: Vec<devices::tormag::plugin::HapticSampler>,
}

/// A replay's controls with what it replays, shown in every snapshot and
/// driven by `GET|PUT /api/v1/replay`.
#[derive(Debug, Clone)]
pub struct Replay {
    pub controls: devices::replay::ReplayControls,
    pub source: String,
    pub session_id: Option<i64>,
}

impl Replay {
    pub fn state(&self) -> protocol::ReplayState {
        let settings = self.controls.settings();
        protocol::ReplayState {
            source: self.source.clone(),
            session_id: self.session_id,
            position_s: self.controls.position_s(),
            duration_s: self.controls.duration_s,
            speed: settings.speed,
            playing: settings.playing,
        }
    }
}

/// What the haptic devices and the interlock act on after each frame: the
/// safe output ([`SafeOutput`]) of the estimates, never a raw frame's.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveEstimate {
    /// Server time of the frame, s.
    pub t_s: f64,
    /// |force of the port on the catheter|, N.
    pub insertion_force_n: f64,
    /// Signed, positive when the vessel resists insertion, N.
    pub axial_force_n: f64,
    /// 1-sigma of the insertion force, N.
    pub uncertainty_n: f64,
    /// Tracking the estimates, held, decaying or without an estimate.
    pub state: OutputState,
    /// Why the output is not tracking.
    pub reason: Option<String>,
    /// The newest frame's own insertion force, N, when it had one.
    pub frame_insertion_force_n: Option<f64>,
}

impl LiveEstimate {
    pub fn to_wire(&self) -> EstimateStatus {
        EstimateStatus {
            state: self.state.as_str().into(),
            reason: self.reason.clone(),
            insertion_force_n: self.insertion_force_n,
            uncertainty_n: self.uncertainty_n,
            frame_insertion_force_n: self.frame_insertion_force_n,
        }
    }
}

/// A declared kinetic friction coefficient as the estimators take it
/// (0: frictionless contacts).
fn friction_of(mu: f64) -> Option<f64> {
    (mu > 0.0).then_some(mu)
}

impl Pipeline {
    pub fn new(started: Instant, catheter: CatheterInfo, devices: DeviceRegistry) -> Pipeline {
        let session = Session::new(
            SessionMethod::Balance,
            catheter.bending_stiffness_nmm2,
            catheter.stiffness_rel_uncertainty,
        );
        Pipeline {
            started,
            seq: 0,
            published_newest_s: Vec::new(),
            catheter,
            devices,
            shape: None,
            reference: WindowedSeries {
                id: "reference",
                label: "reference sensor (recorded ground truth)",
                source: ForceSource::Reference,
                samples: VecDeque::new(),
            },
            estimate: WindowedSeries {
                id: "balance",
                label: "balance estimate (from the image shape)",
                source: ForceSource::Estimate,
                samples: VecDeque::new(),
            },
            session,
            wrist: None,
            robot: None,
            estimates: watch::channel(None).0,
            external_reference: None,
            path: FramePath::new(),
            recorder: None,
            settings: None,
            parked_anatomy: None,
            replay: None,
            timing: None,
            contacts: Vec::new(),
            comparison: None,
            previews: None,
            haptic_samplers: Vec::new(),
        }
    }

    /// Records the haptic devices' newest state beside every frame.
    pub fn with_haptic_samplers(
        mut self,
        samplers: Vec<devices::tormag::plugin::HapticSampler>,
    ) -> Pipeline {
        self.haptic_samplers = samplers;
        self
    }

    /// The frames are `replay`'s: every snapshot says so.
    pub fn with_replay(mut self, replay: Replay) -> Pipeline {
        self.replay = Some(replay);
        self
    }

    /// Estimates with `estimator` instead of balance (its series is named
    /// after it).
    pub fn with_estimator(mut self, estimator: LiveEstimator) -> Pipeline {
        self.session.method = estimator.method();
        self.estimate.id = estimator.name();
        self.estimate.label = estimator.label();
        self
    }

    /// The catheter's pre-curved tip, for the balance (its rest curvature
    /// is not a load).
    pub fn with_tip_curve(mut self, curve: estimators::catheter::TipCurve) -> Pipeline {
        self.session.tip_curve = Some(curve);
        self
    }

    /// The port's calibrated pose as the live balance's prior (`serve
    /// --port`).
    pub fn with_port(mut self, prior: estimators::estimate::PortPrior) -> Pipeline {
        self.session.port_source = estimators::estimate::session::PortSource::Calibrated(prior);
        self
    }

    /// A registered vessel model for the live balance.
    pub fn with_anatomy(mut self, anatomy: estimators::estimate::anatomy::Anatomy) -> Pipeline {
        self.session.anatomy = Some(anatomy);
        self
    }

    /// Kinetic friction coefficient of the contacts (every live estimator;
    /// 0: frictionless).
    pub fn with_friction(mut self, mu: f64) -> Pipeline {
        self.session.friction_mu = friction_of(mu);
        self
    }

    /// Streams the wrist sensor's newest sample with every snapshot.
    pub fn with_wrist(mut self, wrist: watch::Receiver<Option<AngleSample>>) -> Pipeline {
        self.wrist = Some(wrist);
        self
    }

    /// The reference series from a force sensor instead of the shape
    /// source's recorded truth.
    pub fn with_reference(
        mut self,
        label: &'static str,
        readings: watch::Receiver<Option<devices::reference::netft::ForceReading>>,
    ) -> Pipeline {
        self.external_reference = Some((label, readings));
        self
    }

    /// The live estimator's settings as they stand (for `GET
    /// /api/v1/estimator`).
    pub fn estimator_settings(&self) -> protocol::EstimatorSettings {
        protocol::EstimatorSettings {
            method: self.estimate.id.to_string(),
            friction_mu: self.session.friction_mu.unwrap_or(0.0),
            vessels: self.session.anatomy.is_some(),
            vessel_model: None,
            port_prior: None,
            catheter: self.catheter.clone(),
            compare: self
                .comparison
                .as_ref()
                .map(|c| c.estimator.name().to_string()),
        }
    }

    /// Applies the settings `settings` carries whenever they change.
    pub fn with_settings(
        mut self,
        settings: watch::Receiver<protocol::EstimatorSettings>,
    ) -> Pipeline {
        self.settings = Some(settings);
        self
    }

    /// Applies changed settings: the method (its series renamed), the
    /// catheter, the friction, the vessel model on or off (parked, not
    /// dropped).
    fn apply_settings(&mut self) {
        let Some(rx) = self.settings.as_mut() else {
            return;
        };
        if !rx.has_changed().unwrap_or(false) {
            return;
        }
        let wanted = rx.borrow_and_update().clone();
        if let Some(estimator) = LiveEstimator::parse(&wanted.method) {
            if self.estimate.id != estimator.name() {
                tracing::info!("live estimator now {}", estimator.name());
                self.session.method = estimator.method();
                self.estimate.id = estimator.name();
                self.estimate.label = estimator.label();
            }
        }
        let friction_mu = friction_of(wanted.friction_mu);
        self.session.friction_mu = friction_mu;
        if wanted.catheter != self.catheter {
            tracing::info!(
                "live catheter now {} (EI {:.1} N*mm^2)",
                wanted.catheter.id,
                wanted.catheter.bending_stiffness_nmm2
            );
            let compared = self.comparison.as_mut().map(|c| &mut c.session);
            for session in std::iter::once(&mut self.session).chain(compared) {
                session.set_catheter(
                    wanted.catheter.bending_stiffness_nmm2,
                    wanted.catheter.stiffness_rel_uncertainty,
                );
            }
            for anatomy in [&mut self.session.anatomy, &mut self.parked_anatomy]
                .into_iter()
                .flatten()
            {
                anatomy.set_catheter_radius_mm(0.5 * wanted.catheter.outer_diameter_mm);
            }
            self.catheter = wanted.catheter.clone();
        }
        let compare = wanted.compare.as_deref().and_then(LiveEstimator::parse);
        if compare != self.comparison.as_ref().map(|c| c.estimator) {
            tracing::info!(
                "comparison estimator now {}",
                compare.map_or("none", LiveEstimator::name)
            );
            self.comparison = compare.map(|e| Comparison::new(e, &self.session));
        }
        if let Some(c) = &mut self.comparison {
            c.session.friction_mu = friction_mu;
        }
        match (wanted.vessels, self.session.anatomy.is_some()) {
            (false, true) => self.parked_anatomy = self.session.anatomy.take(),
            (true, false) => self.session.anatomy = self.parked_anatomy.take(),
            _ => {}
        }
    }

    /// Records every frame into the running session, if any.
    pub fn with_recorder(mut self, recorder: crate::recorder::Recorder) -> Pipeline {
        self.recorder = Some(recorder);
        self
    }

    pub fn with_robot(mut self, controls: devices::robot::controls::RobotControls) -> Pipeline {
        self.robot = Some(controls);
        self
    }

    /// A subscription to every frame's estimate.
    pub fn estimates(&self) -> watch::Receiver<Option<LiveEstimate>> {
        self.estimates.subscribe()
    }

    /// Takes in one reading (the newest the sensor had).
    pub fn ingest(&mut self, reading: &Reading) {
        self.apply_settings();
        let t_s = reading
            .delivered_at
            .saturating_duration_since(self.started)
            .as_secs_f64();
        let frame = &reading.frame;
        // A panic in the fit or an estimator on a frame nothing foresaw
        // loses that frame, not the pipeline.
        let (fit, estimate, (fit_ms, estimate_ms)) =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.fit_and_estimate(frame, t_s)
            }))
            .unwrap_or_else(|panic| {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                tracing::error!(
                    "the estimator failed on frame {}: {what}",
                    reading.frame_count
                );
                (
                    None,
                    Err(format!("internal error in the estimator: {what}")),
                    (0.0, 0.0),
                )
            });
        self.timing = Some((
            protocol::StageTiming {
                sensing_ms: reading
                    .delivered_at
                    .saturating_duration_since(reading.captured_at)
                    .as_secs_f64()
                    * 1e3,
                fit_ms,
                estimate_ms,
                capture_to_publish_ms: 0.0,
            },
            reading.captured_at,
        ));
        if let Some(c) = &mut self.comparison {
            // A frame the fit refused is the comparison's too.
            let theirs = c
                .pending
                .take()
                .unwrap_or_else(|| Err(estimate.as_ref().err().cloned().unwrap_or_default()));
            let turned_n = c.session.take_friction_turn_n();
            if let Some(inserted_mm) = frame.inserted_length_mm {
                c.path.observe_insertion(inserted_mm);
            }
            let (_, safe) = c.path.finish(t_s, theirs, turned_n);
            if safe.state != OutputState::NoEstimate {
                c.series.push(ForceSample {
                    t_s,
                    insertion_force_n: safe.insertion_force_n,
                    axial_force_n: safe.axial_force_n,
                    sigma_n: None,
                });
            }
        }
        let turned_n = self.session.take_friction_turn_n();
        let (estimate, safe) = self.path.finish(t_s, estimate, turned_n);
        self.contacts = estimate.as_ref().map_or(Vec::new(), |e| {
            e.contacts
                .iter()
                .map(|c| protocol::ContactState {
                    s: c.s,
                    position_mm: c.position_mm.into(),
                    force_n: c.force_n.into(),
                })
                .collect()
        });
        // The plotted estimate is what the hand feels.
        if safe.state != OutputState::NoEstimate {
            self.estimate.push(ForceSample {
                t_s,
                insertion_force_n: safe.insertion_force_n,
                axial_force_n: safe.axial_force_n,
                sigma_n: Some(safe.sigma_n),
            });
        }
        self.estimates.send_replace(Some(LiveEstimate {
            t_s,
            insertion_force_n: safe.insertion_force_n,
            axial_force_n: safe.axial_force_n,
            uncertainty_n: safe.sigma_n,
            state: safe.state,
            reason: safe.reason,
            frame_insertion_force_n: estimate.as_ref().ok().map(|e| e.insertion_force_n),
        }));
        // Serialised only while a session records (not on every live frame).
        let recorded_estimate = self
            .recorder
            .as_ref()
            .filter(|r| r.active().is_some())
            .map(|_| crate::estimate_fields::estimate_json(&estimate));
        let frame_insertion_force_n = estimate.as_ref().ok().map(|e| e.insertion_force_n);
        let fit_error = match (&fit, estimate) {
            (None, Err(reason)) => Some(reason),
            _ => None,
        };
        if let Some(previews) = &reading.previews {
            self.previews = Some(previews.clone());
        }
        self.shape = Some(ShapeSnapshot {
            source: reading.source_id.to_string(),
            frame_time_s: frame.t_s,
            frame_count: reading.frame_count,
            centerline_mm: display_points(&frame.points_mm),
            inserted_length_mm: self.inserted_length_mm(frame),
            tip_moment_nmm: frame.tip_moment_nmm,
            fit,
            fit_error,
        });
        let mut reference_n: Option<(f64, f64)> = None;
        if let Some((label, rx)) = &self.external_reference {
            // The sensor's newest reading, if it is fresh: time-aligned with
            // this frame to within the sensor's sample interval.
            let reading = *rx.borrow();
            if let Some(r) =
                reading.filter(|r| r.received_at.elapsed() < EXTERNAL_REFERENCE_MAX_AGE)
            {
                self.reference.label = label;
                reference_n = Some((r.force_n.norm(), r.force_n.z));
                self.reference.push(ForceSample {
                    t_s,
                    insertion_force_n: r.force_n.norm(),
                    // The sensor's own z axis (vertical, under the phantom).
                    axial_force_n: r.force_n.z,
                    sigma_n: None,
                });
            }
        } else if let Some(truth) = &reading.reference {
            reference_n = Some((truth.insertion_force_n, truth.axial_force_n));
            self.reference.label = if reading.source_id == sim::rig::plugin::RIG_CAMERAS_ID {
                "reference sensor (simulated Mini40 under the phantom)"
            } else {
                "reference sensor (recorded ground truth)"
            };
            self.reference.push(ForceSample {
                t_s,
                insertion_force_n: truth.insertion_force_n,
                axial_force_n: truth.axial_force_n,
                sigma_n: None,
            });
        }
        if let (Some(recorder), Some(estimate)) = (&self.recorder, recorded_estimate) {
            let inserted_length_mm = self.inserted_length_mm(frame);
            let robot = self.robot.as_ref().and_then(robot_snapshot);
            let wrist = self.wrist.as_ref().and_then(|rx| *rx.borrow()).map(|a| {
                serde_json::json!({"angle_deg": a.angle_deg, "grasp": a.grasp,
                    "increment_deg": a.increment_deg, "valid": a.valid})
            });
            let haptics: serde_json::Map<String, serde_json::Value> = self
                .haptic_samplers
                .iter()
                .filter_map(|s| s.read())
                .collect();
            let devices = (robot.is_some() || wrist.is_some() || !haptics.is_empty()).then(|| {
                serde_json::json!({"robot": robot, "wrist": wrist, "haptics": haptics}).to_string()
            });
            recorder.record(|t_s| FrameRow {
                t_s,
                frame_t_s: frame.t_s,
                points_mm: serde_json::to_string(&frame.points_mm).unwrap_or_default(),
                inserted_length_mm,
                estimate,
                frame_insertion_force_n,
                rendered_insertion_force_n: safe.insertion_force_n,
                rendered_axial_force_n: safe.axial_force_n,
                rendered_uncertainty_n: safe.sigma_n,
                rendered_state: safe.state.as_str().to_string(),
                reference_insertion_force_n: reference_n.map(|r| r.0),
                reference_axial_force_n: reference_n.map(|r| r.1),
                devices,
            });
        }
    }

    /// The frame admitted, fitted and estimated: the fit (if any), the
    /// estimate or why there is none, and the fit's and the estimate's
    /// time, ms.
    fn fit_and_estimate(
        &mut self,
        frame: &Frame,
        t_s: f64,
    ) -> (
        Option<FittedShape>,
        Result<ForceEstimate, String>,
        (f64, f64),
    ) {
        let ms = |since: Instant| since.elapsed().as_secs_f64() * 1e3;
        let fitting = Instant::now();
        let fitted = self.fit(frame, t_s);
        let fit_ms = ms(fitting);
        let (shape, fit) = match fitted {
            Ok(fitted) => fitted,
            Err(reason) => return (None, Err(reason), (fit_ms, 0.0)),
        };
        let estimating = Instant::now();
        let estimate = self.estimate_fitted(frame, t_s, &shape);
        let estimate_ms = ms(estimating);
        let inserted_length_mm = self.inserted_length_mm(frame);
        if let Some(c) = &mut self.comparison {
            c.pending = Some(match c.session.refusal() {
                Some(reason) => Err(reason),
                None => Ok(c.session.estimate(&shape, t_s, None, inserted_length_mm)),
            });
        }
        (Some(fit), estimate, (fit_ms, estimate_ms))
    }

    /// The estimate of an admitted, fitted frame, or why there is none.
    fn estimate_fitted(
        &mut self,
        frame: &Frame,
        t_s: f64,
        shape: &estimators::shape::Shape,
    ) -> Result<ForceEstimate, String> {
        if let Some(reason) = self.session.refusal() {
            return Err(reason);
        }
        let inserted_length_mm = self.inserted_length_mm(frame);
        Ok(self.session.estimate(shape, t_s, None, inserted_length_mm))
    }

    /// The frame's inserted length, or the robot encoder's insertion for a
    /// frame without one (the robot is homed with the tip at the port), mm.
    fn inserted_length_mm(&self, frame: &Frame) -> Option<f64> {
        frame
            .inserted_length_mm
            .or_else(|| self.robot.as_ref()?.encoder_insertion_mm())
    }

    /// Admits and fits the frame's centerline (in server time: a replay that
    /// loops restarts its frames' own clock), warm-started from the
    /// previous degree.
    fn fit(&mut self, frame: &Frame, t_s: f64) -> Result<(Shape, FittedShape), String> {
        let started = Instant::now();
        let options = FitOptions {
            inserted_length_mm: self.inserted_length_mm(frame),
            min_bend_radius_mm: Some(self.catheter.outer_diameter_mm),
            ..FitOptions::default()
        };
        let shape = self.path.fit(t_s, &frame.points_mm, options)?.shape;
        let samples = shape.samples(FITTED_SAMPLES);
        let length_mm = shape.length_mm();
        let fitted = FittedShape {
            model: if shape.bezier_degree().is_some() {
                "bezier"
            } else {
                "composite"
            }
            .into(),
            degree: shape.bezier_degree().map(|d| d as u32),
            length_mm,
            length_error: self
                .inserted_length_mm(frame)
                .filter(|l| *l > 0.0)
                .map(|l| (length_mm - l) / l),
            residual_rms_mm: shape.report.residual_rms_mm,
            centerline_mm: samples.iter().map(|x| x.position_mm.into()).collect(),
            curvature_per_mm: samples.iter().map(|x| x.curvature_per_mm).collect(),
            fit_ms: started.elapsed().as_secs_f64() * 1e3,
        };
        Ok((shape, fitted))
    }

    /// The next snapshot at `now`.
    pub fn snapshot(&mut self, now: Instant) -> Snapshot {
        self.seq += 1;
        let forces = [&self.reference, &self.estimate]
            .into_iter()
            .chain(self.comparison.as_ref().map(|c| &c.series))
            .filter(|series| !series.samples.is_empty())
            .map(WindowedSeries::to_wire)
            .collect();
        Snapshot {
            schema: STREAM_SCHEMA_VERSION,
            seq: self.seq,
            server_time_s: now.saturating_duration_since(self.started).as_secs_f64(),
            shape: self.shape.clone(),
            forces,
            forces_increment: false,
            devices: self.devices.states(now),
            catheter: self.catheter.clone(),
            wrist: self
                .wrist
                .as_ref()
                .and_then(|rx| *rx.borrow())
                .map(|a| WristState {
                    t_s: a.t,
                    angle_deg: a.angle_deg,
                    grasp: a.grasp,
                    increment_deg: a.increment_deg,
                    valid: a.valid,
                }),
            robot: self.robot.as_ref().and_then(robot_snapshot),
            estimate_status: self.estimates.borrow().as_ref().map(LiveEstimate::to_wire),
            replay: self.replay.as_ref().map(Replay::state),
            contacts: self.contacts.clone(),
            cameras: self
                .previews
                .take()
                .map(|p| p.as_ref().clone())
                .unwrap_or_default(),
            timing: self.timing.map(|(mut timing, captured_at)| {
                timing.capture_to_publish_ms =
                    now.saturating_duration_since(captured_at).as_secs_f64() * 1e3;
                timing
            }),
            recording: self.recorder.as_ref().and_then(|r| r.active()).map(
                |(session_id, elapsed_s)| protocol::RecordingState {
                    session_id,
                    elapsed_s,
                },
            ),
        }
    }

    /// The next snapshot for the wire (encoded per client variant on
    /// first use).
    pub fn publish(&mut self, now: Instant) -> Published {
        let snapshot = self.snapshot(now);
        let newest_s = snapshot.newest_force_times_s();
        let previous = std::mem::replace(&mut self.published_newest_s, newest_s);
        Published::new(snapshot.seq, Some(snapshot), previous)
    }

    /// Runs until the process stops: one snapshot per new reading, and one
    /// every [`IDLE_PUBLISH_INTERVAL`] while the sensor is silent so that the
    /// console sees devices go stale.
    pub async fn run(
        mut self,
        mut readings: watch::Receiver<Option<Reading>>,
        out: watch::Sender<Arc<Published>>,
    ) {
        let mut idle = tokio::time::interval(IDLE_PUBLISH_INTERVAL);
        idle.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut sensor_open = true;
        let mut last_publish = Instant::now();
        loop {
            tokio::select! {
                changed = readings.changed(), if sensor_open => {
                    if changed.is_err() {
                        tracing::warn!("shape sensor stopped");
                        sensor_open = false;
                        continue;
                    }
                    let reading = readings.borrow_and_update().clone();
                    if let Some(reading) = reading {
                        // The fit and the estimate are CPU work (icord's
                        // swarms tens of ms a frame in a debug build): off
                        // the runtime's worker, so that the websocket
                        // clients' tasks move to another (with icord the
                        // stream had stalled 7.7 s after the first
                        // snapshot).
                        tokio::task::block_in_place(|| self.ingest(&reading));
                    }
                }
                _ = idle.tick() => {
                    if last_publish.elapsed() < IDLE_PUBLISH_INTERVAL {
                        continue;
                    }
                }
            }
            last_publish = Instant::now();
            out.send_replace(Arc::new(self.publish(last_publish)));
        }
    }
}

/// Most raw points a snapshot shows (the fitted centerline is the shape;
/// these are for the eye).
const DISPLAY_POINTS: usize = 100;

/// A frame's points as the snapshot shows them: every k-th when there are
/// more than [`DISPLAY_POINTS`], the last always.
fn display_points(points_mm: &[[f64; 3]]) -> Vec<[f64; 3]> {
    if points_mm.len() <= DISPLAY_POINTS {
        return points_mm.to_vec();
    }
    let step = points_mm.len().div_ceil(DISPLAY_POINTS);
    let mut shown: Vec<[f64; 3]> = points_mm.iter().step_by(step).copied().collect();
    if !(points_mm.len() - 1).is_multiple_of(step) {
        shown.push(points_mm[points_mm.len() - 1]);
    }
    shown
}

/// The robot's encoders, target and interlock as the stream and the REST API
/// show them; None until the robot reports.
pub fn robot_snapshot(controls: &devices::robot::controls::RobotControls) -> Option<RobotSnapshot> {
    let (at, target) = (*controls.robot.lock().expect("robot lock"))?;
    let safety = controls.safety.lock().expect("safety lock");
    Some(RobotSnapshot {
        insertion_mm: at.insertion_mm,
        rotation_deg: at.rotation_deg,
        target_insertion_mm: target.insertion_mm,
        target_rotation_deg: target.rotation_deg,
        interactive: controls.interactive,
        held: safety.interlock.held().map(|h| h.to_string()),
        force_limit_n: Some(safety.interlock.force_limit_n),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use devices::input::TruthRecord;
    use protocol::DeviceKind;

    fn catheter() -> CatheterInfo {
        CatheterInfo {
            id: "c".into(),
            length_mm: 80.0,
            outer_diameter_mm: 2.14,
            bending_stiffness_nmm2: 715.7,
            stiffness_rel_uncertainty: 0.0,
        }
    }

    fn reading(started: Instant, t_s: f64, force_n: f64, count: u64) -> Reading {
        Reading {
            source_id: "replay",
            frame: Arc::new(Frame {
                t_s,
                points_mm: (0..5).map(|i| [t_s * i as f64 / 4.0, 0.0, 0.0]).collect(),
                inserted_length_mm: Some(50.0),
                tip_moment_nmm: None,
            }),
            reference: Some(TruthRecord {
                t_s,
                insertion_force_n: force_n,
                base_force_n: [force_n, 0.0, 0.0],
                axial_force_n: force_n,
            }),
            frame_count: count,
            delivered_at: started + Duration::from_secs_f64(t_s),
            captured_at: started + Duration::from_secs_f64(t_s),
            previews: None,
        }
    }

    #[test]
    fn snapshots_carry_shape_windowed_forces_and_increasing_seq() {
        let started = Instant::now();
        let health = DeviceHealth::new(
            "replay",
            DeviceKind::ShapeSensor,
            "r",
            Duration::from_secs(1),
        );
        let mut pipeline = Pipeline::new(started, catheter(), DeviceRegistry::new(vec![health]));
        let empty = pipeline.snapshot(started);
        assert_eq!(empty.seq, 1);
        assert!(empty.shape.is_none() && empty.forces.is_empty());
        assert_eq!(empty.devices.len(), 1);

        // 15 s of readings at 10 Hz: the force window keeps the last 10 s.
        for k in 0..150 {
            pipeline.ingest(&reading(started, k as f64 * 0.1, k as f64 * 0.01, k + 1));
        }
        let snap = pipeline.snapshot(started + Duration::from_secs(15));
        assert_eq!(snap.seq, 2);
        let shape = snap.shape.unwrap();
        assert_eq!(shape.frame_count, 150);
        // The last frame is a straight 14.9 mm segment: a straight Bezier.
        let fit = shape.fit.as_ref().expect("the frame was fitted");
        assert!(fit.degree.is_some(), "{fit:?}");
        assert!((fit.length_mm - 14.9).abs() < 1e-9, "{}", fit.length_mm);
        assert_eq!(fit.centerline_mm.len(), FITTED_SAMPLES);
        assert!(fit.curvature_per_mm.iter().all(|k| k.abs() < 1e-9));
        assert!((shape.frame_time_s - 14.9).abs() < 1e-9);
        let samples = &snap.forces[0].samples;
        let span = samples.last().unwrap().t_s - samples[0].t_s;
        assert!(
            span <= FORCE_WINDOW_S + 1e-9 && span > FORCE_WINDOW_S - 0.11,
            "{span}"
        );
        assert!((samples.last().unwrap().insertion_force_n - 1.49).abs() < 1e-9);

        let published = pipeline.publish(started + Duration::from_secs(15));
        assert_eq!(published.seq, 3);
        let back: Snapshot =
            serde_json::from_str(published.encoded(Topics::all(), false).as_str()).unwrap();
        assert_eq!(back.seq, 3);
    }

    /// A comparison runs the second method on the same frames through a
    /// safe output of its own: its series is what a pipeline running that
    /// method live renders, sample for sample, beside the live method's.
    #[test]
    fn a_comparison_series_is_what_the_other_method_renders_live() {
        let started = Instant::now();
        let pipeline_with = |method: &str, compare: Option<&str>| {
            let settings = protocol::EstimatorSettings {
                method: method.into(),
                compare: compare.map(str::to_string),
                ..Pipeline::new(started, catheter(), DeviceRegistry::new(vec![]))
                    .estimator_settings()
            };
            let (tx, mut rx) = watch::channel(settings);
            rx.mark_changed();
            let pipeline =
                Pipeline::new(started, catheter(), DeviceRegistry::new(vec![])).with_settings(rx);
            (pipeline, tx)
        };
        // A catheter bent along an arc (radius 150 mm, 60 mm long) that
        // bends a little further each frame.
        let bent = |k: u64| {
            let t_s = k as f64 / 30.0;
            let radius_mm = 150.0 - 0.5 * k as f64;
            let points_mm = (0..60)
                .map(|i| {
                    let a = i as f64 / radius_mm;
                    [radius_mm * (1.0 - a.cos()), 0.0, radius_mm * a.sin()]
                })
                .collect();
            Reading {
                frame: Arc::new(Frame {
                    t_s,
                    points_mm,
                    inserted_length_mm: Some(60.0),
                    tip_moment_nmm: None,
                }),
                ..reading(started, t_s, 0.0, k + 1)
            }
        };
        let (mut compared, _settings) = pipeline_with("balance", Some("icord"));
        let (mut icord, _icord_settings) = pipeline_with("icord", None);
        for k in 0..40 {
            compared.ingest(&bent(k));
            icord.ingest(&bent(k));
        }
        let now = started + Duration::from_secs(2);
        let (compared, icord) = (compared.snapshot(now), icord.snapshot(now));
        let series = |s: &Snapshot, source: ForceSource| {
            s.forces.iter().find(|f| f.source == source).cloned()
        };
        let live = series(&compared, ForceSource::Estimate).expect("the live series");
        let comparison = series(&compared, ForceSource::Comparison).expect("the comparison");
        let alone = series(&icord, ForceSource::Estimate).expect("icord live");
        assert_eq!(
            (live.id.as_str(), comparison.id.as_str()),
            ("balance", "compare:icord")
        );
        assert!(
            comparison.samples.len() > 30,
            "{}",
            comparison.samples.len()
        );
        assert_eq!(comparison.samples.len(), alone.samples.len());
        for (a, b) in comparison.samples.iter().zip(&alone.samples) {
            assert_eq!(a.t_s, b.t_s);
            assert!((a.insertion_force_n - b.insertion_force_n).abs() < 1e-12);
        }
        assert!(
            comparison.samples.last().unwrap().insertion_force_n > 0.01,
            "a bent catheter carries a load"
        );
        assert!(series(&icord, ForceSource::Comparison).is_none());
    }

    #[test]
    fn dense_frames_are_thinned_for_display_to_their_last_point() {
        let points: Vec<[f64; 3]> = (0..100_000).map(|i| [i as f64, 0.0, 0.0]).collect();
        let shown = display_points(&points);
        assert!(shown.len() <= DISPLAY_POINTS + 1, "{}", shown.len());
        assert_eq!(shown[0], points[0]);
        assert_eq!(*shown.last().unwrap(), points[99_999]);
        assert_eq!(display_points(&points[..10]), points[..10].to_vec());
    }
}
