//! Wire types shared by the `cathsense` server and the browser console.
//!
//! Everything here is plain data with serde derives: no I/O, no async, so the
//! crate compiles unchanged for the server (x86_64) and the console (wasm32).
//! Units are part of every field name (`_mm`, `_n`, `_s`, `_hz`, `_ms`);
//! vectors are in the rig's world frame unless the name says otherwise.

use serde::{Deserialize, Serialize};

/// Version of the websocket snapshot schema; bumped on incompatible changes.
pub const STREAM_SCHEMA_VERSION: u32 = 2;

/// Path of the snapshot websocket.
pub const STREAM_PATH: &str = "/api/v1/stream";
/// Path of the health endpoint.
pub const HEALTH_PATH: &str = "/api/v1/health";
/// REST: `POST` a [`RobotTarget`] to move the rig's robot (interactive
/// mode); answers with the accepted target.
pub const ROBOT_TARGET_PATH: &str = "/api/v1/robot/target";
/// REST: `POST` (no body) to release the insertion interlock, the
/// operator's explicit action; refused (409) while its cause persists.
pub const ROBOT_RESUME_PATH: &str = "/api/v1/robot/resume";
/// REST: `GET` the robot's limits and state ([`RobotInfo`]).
pub const ROBOT_PATH: &str = "/api/v1/robot";
/// REST: `GET` every device plugin's [`DeviceState`]; `/{id}` one.
pub const DEVICES_PATH: &str = "/api/v1/devices";
/// REST: `GET` the catheter library ([`CatheterEntry`]); `/{id}` one.
pub const CATHETERS_PATH: &str = "/api/v1/catheters";
/// REST: `POST` a [`SessionStart`] to record a session, `GET` the
/// sessions ([`SessionInfo`]); `/{id}`, `/{id}/stop`, `/{id}/events`,
/// `/{id}/metrics`, `/{id}/export`.
pub const SESSIONS_PATH: &str = "/api/v1/sessions";
/// REST: `GET` the live estimator's [`EstimatorSettings`], `PUT` an
/// [`EstimatorUpdate`].
pub const ESTIMATOR_PATH: &str = "/api/v1/estimator";
/// REST: `GET` the vessel model the live estimator uses ([`VesselModel`]).
pub const VESSELS_PATH: &str = "/api/v1/vessels";
/// REST: `GET` the haptic rendering's [`HapticsSettings`], `PUT` a
/// [`HapticsUpdate`].
pub const HAPTICS_PATH: &str = "/api/v1/haptics";
/// REST: `GET` the OpenAPI 3.1 document of every REST endpoint.
pub const OPENAPI_PATH: &str = "/api/v1/openapi.json";

/// One message on `/api/v1/stream`: the pipeline's latest state.
///
/// Each client receives the newest snapshot available when it is ready to
/// send; a slow client skips snapshots (visible as gaps in `seq`) and never
/// receives a backlog. A client chooses what it receives with
/// `?topics=` ([`Topic`]); the fields of topics it did not choose are empty.
/// The forces come once: the first message (and any after a gap in `seq`)
/// carries the whole window, the others only the samples since the
/// previous `seq` (`forces_increment`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Snapshot {
    /// [`STREAM_SCHEMA_VERSION`] of the server that sent it.
    pub schema: u32,
    /// Strictly increasing by one per published snapshot, from 1.
    pub seq: u64,
    /// Seconds since server start on the server's monotonic clock.
    pub server_time_s: f64,
    /// The shape that this snapshot shows, if any frame has arrived yet.
    pub shape: Option<ShapeSnapshot>,
    /// Force time series, newest sample last; windowed to
    /// [`FORCE_WINDOW_S`] seconds of `server_time_s`, or, when
    /// `forces_increment`, only the samples after snapshot `seq - 1`'s.
    pub forces: Vec<ForceSeries>,
    /// `forces` holds only the samples since the previous snapshot (this
    /// client received `seq - 1`): append them to the series of the same
    /// `id` and drop what falls out of the window. False: the whole window.
    #[serde(default)]
    pub forces_increment: bool,
    /// Every device plugin the server runs, connected or not.
    pub devices: Vec<DeviceState>,
    /// The catheter the estimators assume.
    pub catheter: CatheterInfo,
    /// The MiCarp wrist sensor's newest state, when one runs.
    pub wrist: Option<WristState>,
    /// The patient robot, when the rig drives one.
    #[serde(default)]
    pub robot: Option<RobotSnapshot>,
    /// What the haptic devices and the interlock act on now, and why it is
    /// not the newest frame's estimate when it is not.
    #[serde(default)]
    pub estimate_status: Option<EstimateStatus>,
    /// Set when the frames are a replay (a recorded session or a frames
    /// file), not live: where it is and how it plays.
    #[serde(default)]
    pub replay: Option<ReplayState>,
    /// The session recording now, if any.
    #[serde(default)]
    pub recording: Option<RecordingState>,
    /// Where the newest frame's time went, ms.
    #[serde(default)]
    pub timing: Option<StageTiming>,
    /// The newest frame's estimated contacts (empty when it had no
    /// estimate): locus, and force on the catheter.
    #[serde(default)]
    pub contacts: Vec<ContactState>,
    /// New camera previews (subscribers of [`Topic::Cameras`]): only in
    /// the snapshot after the shape sensor made them, every two seconds;
    /// keep the last ones shown until the next.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cameras: Vec<CameraPreview>,
}

/// One camera's image, downscaled, with the segmented catheter centerline
/// drawn over it (green) and the port marked: what the stereo pipeline saw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CameraPreview {
    /// `left` or `right`.
    pub camera: String,
    /// The frame's time, s (the shape sensor's clock).
    pub t_s: f64,
    pub width_px: u32,
    pub height_px: u32,
    /// Centerline pixels the segmentation found in the full image.
    pub segmented_px: usize,
    /// The JPEG, base64 (a `data:image/jpeg;base64,` URL's payload).
    pub jpeg_base64: String,
}

/// What a stream client may subscribe to (`?topics=shape,forces,...`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Topic {
    /// `shape`, `contacts`, `catheter`.
    Shape,
    /// `forces`, `estimate_status`, `timing`.
    Forces,
    /// `devices`, `wrist`, `robot`.
    Devices,
    /// `estimate_status` (held, invalid), `robot` (the interlock) and the
    /// faulted `devices` (every device with [`Topic::Devices`]).
    Alarms,
    /// `recording`, `replay`.
    Session,
    /// `cameras`: downscaled previews of the camera images with the
    /// segmentation drawn over them, every two seconds.
    Cameras,
}

impl Topic {
    pub const ALL: [Topic; 6] = [
        Topic::Shape,
        Topic::Forces,
        Topic::Devices,
        Topic::Alarms,
        Topic::Session,
        Topic::Cameras,
    ];
    /// What a client that names no topics receives.
    pub const DEFAULT: [Topic; 4] = [Topic::Shape, Topic::Forces, Topic::Devices, Topic::Alarms];

    pub fn name(self) -> &'static str {
        match self {
            Topic::Shape => "shape",
            Topic::Forces => "forces",
            Topic::Devices => "devices",
            Topic::Alarms => "alarms",
            Topic::Session => "session",
            Topic::Cameras => "cameras",
        }
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// A set of [`Topic`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Topics(u8);

impl Topics {
    pub fn all() -> Topics {
        Topics::of(&Topic::ALL)
    }

    pub fn of(topics: &[Topic]) -> Topics {
        Topics(topics.iter().fold(0, |bits, t| bits | t.bit()))
    }

    pub fn contains(self, topic: Topic) -> bool {
        self.0 & topic.bit() != 0
    }

    /// Parses a comma-separated list (`shape,forces`); an empty list is
    /// [`Topic::DEFAULT`]. The error names the unknown topic and the known ones.
    pub fn parse(list: &str) -> Result<Topics, String> {
        let names: Vec<&str> = list
            .split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .collect();
        if names.is_empty() {
            return Ok(Topics::of(&Topic::DEFAULT));
        }
        let mut topics = Vec::new();
        for name in names {
            let topic = Topic::ALL
                .into_iter()
                .find(|t| t.name() == name)
                .ok_or_else(|| {
                    let known: Vec<&str> = Topic::ALL.iter().map(|t| t.name()).collect();
                    format!("unknown topic {name:?} (topics: {})", known.join(", "))
                })?;
            topics.push(topic);
        }
        Ok(Topics::of(&topics))
    }

    /// The comma-separated list [`Topics::parse`] reads.
    pub fn to_query(self) -> String {
        Topic::ALL
            .iter()
            .filter(|t| self.contains(**t))
            .map(|t| t.name())
            .collect::<Vec<_>>()
            .join(",")
    }
}

impl Snapshot {
    /// This snapshot as a client subscribed to `topics` receives it: the
    /// fields of the others emptied.
    pub fn for_topics(&self, topics: Topics) -> Snapshot {
        let mut out = self.clone();
        if !topics.contains(Topic::Shape) {
            out.shape = None;
            out.contacts.clear();
        }
        if !topics.contains(Topic::Forces) {
            out.forces.clear();
            out.timing = None;
            if !topics.contains(Topic::Alarms) {
                out.estimate_status = None;
            }
        }
        if !topics.contains(Topic::Devices) {
            out.wrist = None;
            if topics.contains(Topic::Alarms) {
                out.devices.retain(|d| d.status == DeviceStatus::Fault);
            } else {
                out.devices.clear();
                out.robot = None;
            }
        }
        if !topics.contains(Topic::Session) {
            out.recording = None;
            out.replay = None;
        }
        if !topics.contains(Topic::Cameras) {
            out.cameras.clear();
        }
        out
    }

    /// Each force series' id and newest sample time, s.
    pub fn newest_force_times_s(&self) -> Vec<(String, f64)> {
        self.forces
            .iter()
            .filter_map(|f| Some((f.id.clone(), f.samples.last()?.t_s)))
            .collect()
    }

    /// Keeps of each force series only the samples after the previous
    /// snapshot's newest of the same id (`previous_newest_s`, from
    /// [`Snapshot::newest_force_times_s`]; all of a series it lacks) and
    /// marks the snapshot an increment.
    pub fn forces_since(&mut self, previous_newest_s: &[(String, f64)]) {
        for series in &mut self.forces {
            let newest = previous_newest_s
                .iter()
                .find(|(id, _)| *id == series.id)
                .map(|(_, t)| *t);
            if let Some(newest) = newest {
                series.samples.retain(|s| s.t_s > newest);
            }
        }
        self.forces_increment = true;
    }
}

/// What a stream client keeps of the forces: the window, rebuilt from the
/// increments.
#[derive(Debug, Clone, Default)]
pub struct ForceWindow {
    forces: Vec<ForceSeries>,
}

impl ForceWindow {
    /// Completes `snapshot`'s forces: an increment is merged into the
    /// window and the snapshot given the window; a whole window replaces it.
    pub fn complete(&mut self, snapshot: &mut Snapshot) {
        if snapshot.forces_increment {
            self.merge(std::mem::take(&mut snapshot.forces));
            snapshot.forces = self.forces.clone();
            snapshot.forces_increment = false;
        } else {
            self.forces = snapshot.forces.clone();
        }
    }

    /// Appends an increment's force samples to the window of each series
    /// and drops those more than [`FORCE_WINDOW_S`] older than the
    /// series' newest (the server's rule).
    fn merge(&mut self, increment: Vec<ForceSeries>) {
        for series in increment {
            match self.forces.iter_mut().find(|w| w.id == series.id) {
                Some(w) => {
                    w.label = series.label;
                    w.source = series.source;
                    w.samples.extend(series.samples);
                }
                None => self.forces.push(series),
            }
        }
        for w in &mut self.forces {
            if let Some(newest) = w.samples.last().map(|s| s.t_s) {
                w.samples.retain(|s| newest - s.t_s <= FORCE_WINDOW_S);
            }
        }
    }
}

/// One estimated contact: normalised arc length `s`, where (mm, world
/// frame) and the force on the catheter there (N).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ContactState {
    pub s: f64,
    pub position_mm: [f64; 3],
    pub force_n: [f64; 3],
}

/// The vessel model the live estimator uses (`GET /api/v1/vessels`): the
/// registered tube network the console draws around the catheter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct VesselModel {
    /// Where it came from: a file, or the rig's registered phantom.
    pub source: String,
    /// The model's name (`vessels.json`'s `name`).
    pub name: String,
    pub vessels: Vec<VesselTube>,
}

/// One tube of a [`VesselModel`]: its centerline points with the lumen's
/// radius there, `[x, y, z, radius]`, mm, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct VesselTube {
    pub name: String,
    pub points_mm: Vec<[f64; 4]>,
}

/// The newest frame's path through the server, ms: sensing (segmentation
/// and triangulation of its images; 0 for a replayed frame), the shape fit,
/// the estimate, and from the images' capture to this snapshot's publication.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct StageTiming {
    pub sensing_ms: f64,
    pub fit_ms: f64,
    pub estimate_ms: f64,
    pub capture_to_publish_ms: f64,
}

/// The session being recorded: its id and how long it has run, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RecordingState {
    pub session_id: i64,
    pub elapsed_s: f64,
}

/// Path of the replay's controls: `GET` its state, `PUT` a [`ReplayUpdate`].
pub const REPLAY_PATH: &str = "/api/v1/replay";

/// A replay's state: what it replays, its playhead and how it plays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ReplayState {
    /// What is replayed (`session 3: name`, or the frames file).
    pub source: String,
    /// The recorded session replayed, if it is one.
    pub session_id: Option<i64>,
    /// The newest frame shown, s from the first; one pass lasts `duration_s`.
    pub position_s: f64,
    pub duration_s: f64,
    /// Recorded seconds per second.
    pub speed: f64,
    pub playing: bool,
}

/// Body of `PUT /api/v1/replay` (unknown fields refused): speed in
/// [0.1, 10], a seek to `position_s` within [0, duration_s], play or pause.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ReplayUpdate {
    pub speed: Option<f64>,
    pub position_s: Option<f64>,
    pub playing: Option<bool>,
}

/// The rendered force's state: `tracking` the estimates, `held` at the last
/// trusted value (the newest frame was not trusted), `decaying` to zero
/// after a hold, or `no_estimate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct EstimateStatus {
    pub state: String,
    /// Why the output is not tracking: the frame's rejection or the gate.
    pub reason: Option<String>,
    /// The rendered insertion force and its 1-sigma, N.
    pub insertion_force_n: f64,
    pub uncertainty_n: f64,
    /// The newest frame's own estimate, N, when it had one.
    pub frame_insertion_force_n: Option<f64>,
}

/// The patient robot: where its encoders are and where it is going.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotSnapshot {
    /// Encoder insertion, mm.
    pub insertion_mm: f64,
    /// Encoder rotation, deg.
    pub rotation_deg: f64,
    /// The target it moves to, mm / deg.
    pub target_insertion_mm: f64,
    pub target_rotation_deg: f64,
    /// Whether the console drives it (`serve --rig interactive`); else a
    /// scripted operator does.
    pub interactive: bool,
    /// Why insertion is held by the force interlock, if it is (retraction
    /// and rotation stay allowed; resume with [`ROBOT_RESUME_PATH`]).
    #[serde(default)]
    pub held: Option<String>,
    /// The interlock's force limit, N: insertion holds above it (`serve
    /// --force-limit`); the console draws it on the force plot.
    #[serde(default)]
    pub force_limit_n: Option<f64>,
}

/// A position target for the robot (REST body of [`ROBOT_TARGET_PATH`];
/// unknown fields are refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RobotTarget {
    /// Insertion, mm (0 to the catheter's length).
    pub insertion_mm: f64,
    /// Rotation, deg.
    pub rotation_deg: f64,
}

/// The surgeon's catheter rotation as MiCarp measures it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct WristState {
    /// Board time of the sample, s.
    pub t_s: f64,
    /// Rotation about the catheter axis, deg.
    pub angle_deg: f64,
    /// Whether the catheter is grasped.
    pub grasp: bool,
    /// Rotation since the last grasp-ON (what the robot replicates), deg.
    pub increment_deg: f64,
    /// False for a rejected or unobservable sample.
    pub valid: bool,
}

/// The catheter in use, as the console shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CatheterInfo {
    /// Library id or file name.
    pub id: String,
    pub length_mm: f64,
    pub outer_diameter_mm: f64,
    /// Bending stiffness EI, N*mm^2.
    pub bending_stiffness_nmm2: f64,
    /// Relative 1-sigma uncertainty of EI (0.034 = 3.4 %).
    pub stiffness_rel_uncertainty: f64,
}

/// Seconds of force history carried by each snapshot.
pub const FORCE_WINDOW_S: f64 = 10.0;

/// The catheter shape of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ShapeSnapshot {
    /// Id of the shape-sensor plugin that produced the frame.
    pub source: String,
    /// The frame's own timestamp `t` (s), as the sensor stamped it.
    pub frame_time_s: f64,
    /// How many frames this source has delivered since the server started.
    pub frame_count: u64,
    /// Catheter centerline from the port (first point) to the tip (last), mm.
    pub centerline_mm: Vec<[f64; 3]>,
    /// Robot-inserted length beyond the port, mm, when the source knows it.
    pub inserted_length_mm: Option<f64>,
    /// Tip moment applied by a steerable catheter's tendon, N*mm, if known.
    pub tip_moment_nmm: Option<f64>,
    /// The fitted centerline, when the frame could be fitted.
    pub fit: Option<FittedShape>,
    /// Why the frame could not be fitted, when it could not.
    pub fit_error: Option<String>,
}

/// Points of a fitted centerline sent per snapshot (evenly spaced in s).
pub const FITTED_SAMPLES: usize = 101;

/// The centerline fitted to one frame (estimators::shape).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FittedShape {
    /// "bezier" (published single curve) or "composite".
    pub model: String,
    /// Degree of the Bezier; None for the composite curve.
    pub degree: Option<u32>,
    /// Arc length of the fitted centerline, mm.
    pub length_mm: f64,
    /// (length - inserted length) / inserted length, when known.
    pub length_error: Option<f64>,
    /// RMS distance of the frame's points from the curve, mm.
    pub residual_rms_mm: f64,
    /// Centerline at [`FITTED_SAMPLES`] evenly spaced s in [0, 1], mm.
    pub centerline_mm: Vec<[f64; 3]>,
    /// Curvature at the same samples, 1/mm.
    pub curvature_per_mm: Vec<f64>,
    /// Time the fit took on the server, ms.
    pub fit_ms: f64,
}

/// Where a force series comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ForceSource {
    /// Measured by a reference sensor, or recorded ground truth replayed.
    Reference,
    /// Estimated from the catheter shape.
    Estimate,
    /// Estimated from the same shapes by a second method, for comparison
    /// (`PUT /api/v1/estimator {"compare"}`; id `compare:METHOD`): what the
    /// hand would feel with it; nothing acts on it.
    Comparison,
}

/// A named insertion-force time series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ForceSeries {
    /// Stable id, e.g. `reference` or `balance`.
    pub id: String,
    /// Human-readable label for legends.
    pub label: String,
    pub source: ForceSource,
    /// Oldest first.
    pub samples: Vec<ForceSample>,
}

/// One insertion-force sample (sign conventions as in docs/formats.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ForceSample {
    /// Server time of the sample, s (continuous across replay loops).
    pub t_s: f64,
    /// Magnitude of the force the port exerts on the catheter, N.
    pub insertion_force_n: f64,
    /// Component of that force along the port tangent d1, N; positive when
    /// the vessel resists insertion.
    pub axial_force_n: f64,
    /// 1-sigma of the insertion force, N, where the source states one (the
    /// rendered estimate's; a reference sensor's is not sent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_n: Option<f64>,
}

/// What kind of device a plugin drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum DeviceKind {
    ShapeSensor,
    ForceSensor,
    WristSensor,
    HapticBrake,
    PatientRobot,
}

/// Connection status of a device plugin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum DeviceStatus {
    /// Started, no sample yet.
    Connecting,
    /// Samples arriving.
    Connected,
    /// Was connected, samples stopped (stale) or link closed; retrying.
    Disconnected,
    /// Unrecoverable until the operator acts; `detail` says why.
    Fault,
}

/// Health of one device plugin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DeviceState {
    /// Stable id, e.g. `replay`.
    pub id: String,
    pub kind: DeviceKind,
    /// Human-readable description (what it is, where it reads from).
    pub name: String,
    pub status: DeviceStatus,
    /// Extra information for the operator (last error, file, port).
    pub detail: String,
    /// Samples delivered since start.
    pub sample_count: u64,
    /// Measured sample rate over the last second or so, Hz.
    pub sample_rate_hz: Option<f64>,
    /// Time since the last sample, ms.
    pub last_sample_age_ms: Option<f64>,
    /// Errors seen since start (malformed input, dropped links).
    pub error_count: u64,
}

/// Body of `GET /api/v1/health`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Health {
    /// Server crate version.
    pub version: String,
    /// Seconds since server start.
    pub uptime_s: f64,
    /// Every device plugin; `connected_devices` counts those connected.
    pub devices: Vec<DeviceState>,
    pub connected_devices: usize,
    pub catheter: CatheterInfo,
    /// The live estimate's state (None before the first frame).
    #[serde(default)]
    pub estimate: Option<EstimateStatus>,
}

/// Error body of every REST endpoint: what is wrong, and the field of the
/// request it concerns when one does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ApiError {
    pub error: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// Body of `GET /api/v1/robot`: the patient robot, its limits and state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotInfo {
    /// Whether the console drives it (`serve --rig interactive`).
    pub interactive: bool,
    /// The insertion a target may ask for, mm.
    pub min_insertion_mm: f64,
    pub max_insertion_mm: f64,
    /// The rotation a target may ask for, deg (either way).
    pub max_rotation_deg: f64,
    /// Encoders, target and interlock; None until the robot reports.
    pub state: Option<RobotSnapshot>,
}

/// One catheter of the library, as `GET /api/v1/catheters` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CatheterEntry {
    /// The catheter's mechanics as the estimators use them.
    #[serde(flatten)]
    pub info: CatheterInfo,
    /// Whether the server's estimators use it now.
    pub in_use: bool,
}

/// Body of `POST /api/v1/sessions` (unknown fields refused).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SessionStart {
    /// A name for the list (default: the start time).
    #[serde(default)]
    pub name: Option<String>,
}

/// Body of `POST /api/v1/sessions/{id}/events` (unknown fields refused).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SessionEvent {
    /// What happened ("contrast injected", "tip at the arch"), 1-200
    /// characters.
    pub label: String,
}

/// A recorded session as `GET /api/v1/sessions` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionInfo {
    pub id: i64,
    pub name: String,
    /// Start, seconds since the Unix epoch.
    pub started_unix_s: f64,
    /// From start to stop (or to the last frame kept), s.
    pub duration_s: f64,
    /// Frames recorded.
    pub frames: u64,
    /// `recording`, `complete`, or `incomplete` (the server stopped while
    /// recording: everything up to its last second is kept).
    pub state: String,
}

/// An annotation of a session, at `t_s` seconds from its start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionAnnotation {
    pub t_s: f64,
    pub label: String,
}

/// Body of `GET /api/v1/sessions/{id}`: the session, its annotations and
/// what it was recorded with (software version, catheter, estimator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionDetail {
    #[serde(flatten)]
    pub info: SessionInfo,
    pub events: Vec<SessionAnnotation>,
    pub software_version: String,
    /// The configuration it was recorded with, as JSON.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub config: serde_json::Value,
    /// Its re-analyses (`cathsense reanalyze`), oldest first.
    #[serde(default)]
    pub analyses: Vec<AnalysisInfo>,
}

/// A re-analysis of a recorded session: another method or catheter run over
/// its recorded frames, stored beside the original.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AnalysisInfo {
    pub id: i64,
    pub session_id: i64,
    pub method: String,
    /// The catheter assumed: a library id or a file name.
    pub catheter: String,
    pub software_version: String,
    /// When it was stored, seconds since the Unix epoch.
    pub created_unix_s: f64,
    pub frames: u64,
}

/// The live estimator as `GET /api/v1/estimator` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct EstimatorSettings {
    /// `balance` (the default), `icord` or `ifem`.
    pub method: String,
    /// Kinetic friction coefficient of the contacts (0: frictionless).
    pub friction_mu: f64,
    /// Whether balance uses the registered vessel model (when one is
    /// loaded: `vessel_model`).
    pub vessels: bool,
    /// The vessel model loaded at start, if any (read-only).
    pub vessel_model: Option<String>,
    /// The port's pose prior given at start, if any (read-only).
    pub port_prior: Option<String>,
    /// The catheter the estimators assume (its stiffness scales every
    /// force; its diameter bounds the fit's curvature).
    pub catheter: CatheterInfo,
    /// A second method run on the same frames for comparison (its series
    /// is [`ForceSource::Comparison`]; without the vessel model), if any.
    #[serde(default)]
    pub compare: Option<String>,
}

/// Body of `PUT /api/v1/estimator`: the settings to change (unknown fields
/// refused). A change takes effect on the next frame; the safe output holds
/// through the step until three frames agree.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct EstimatorUpdate {
    pub method: Option<String>,
    /// 0-1.
    pub friction_mu: Option<f64>,
    pub vessels: Option<bool>,
    /// A catheter library id (`GET /api/v1/catheters`): the catheter now
    /// in the patient.
    pub catheter: Option<String>,
    /// A second method to run for comparison (`balance`, `icord`, `ifem`;
    /// not the live one), or `none`.
    pub compare: Option<String>,
}

/// How the haptic devices render the force (`GET /api/v1/haptics`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct HapticsSettings {
    /// Off: every device at its fall-back (TorMag's lowest force, the DC
    /// motor's zero).
    pub enabled: bool,
    /// Rendered force per estimated axial force (0-2).
    pub gain: f64,
    /// Largest force rendered, N (0-10].
    pub force_limit_n: f64,
    /// The haptic devices running (read-only).
    pub devices: Vec<String>,
}

/// Body of `PUT /api/v1/haptics` (unknown fields refused).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct HapticsUpdate {
    pub enabled: Option<bool>,
    pub gain: Option<f64>,
    pub force_limit_n: Option<f64>,
}

/// Path of the console's login: `POST {"token"}` sets the token cookie.
pub const LOGIN_PATH: &str = "/api/v1/login";
/// Path of the console's logout: clears the token cookie.
pub const LOGOUT_PATH: &str = "/api/v1/logout";

/// Body of `POST /api/v1/login` (unknown fields refused).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Login {
    /// A token from `cathsense token add`.
    pub token: String,
}

/// Who a login or a token is: its name and `operator` or `observer`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Identity {
    pub name: String,
    pub role: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_snapshot() -> Snapshot {
        Snapshot {
            schema: STREAM_SCHEMA_VERSION,
            seq: 7,
            server_time_s: 1.5,
            shape: Some(ShapeSnapshot {
                source: "replay".into(),
                frame_time_s: 0.033,
                frame_count: 2,
                centerline_mm: vec![[0.0, 0.0, 0.0], [1.0, 0.5, -0.25]],
                inserted_length_mm: Some(50.0),
                tip_moment_nmm: None,
                fit: Some(FittedShape {
                    model: "bezier".into(),
                    degree: Some(3),
                    length_mm: 50.2,
                    length_error: Some(0.004),
                    residual_rms_mm: 0.39,
                    centerline_mm: vec![[0.0; 3], [50.2, 0.0, 0.0]],
                    curvature_per_mm: vec![0.0, 0.001],
                    fit_ms: 0.8,
                }),
                fit_error: None,
            }),
            forces_increment: false,
            forces: vec![ForceSeries {
                id: "reference".into(),
                label: "reference".into(),
                source: ForceSource::Reference,
                samples: vec![ForceSample {
                    t_s: 1.5,
                    insertion_force_n: 0.19,
                    axial_force_n: -0.01,
                    sigma_n: Some(0.02),
                }],
            }],
            devices: vec![DeviceState {
                id: "replay".into(),
                kind: DeviceKind::ShapeSensor,
                name: "frames replay".into(),
                status: DeviceStatus::Connected,
                detail: String::new(),
                sample_count: 2,
                sample_rate_hz: Some(30.0),
                last_sample_age_ms: Some(3.0),
                error_count: 0,
            }],
            catheter: CatheterInfo {
                id: "runway-6fr".into(),
                length_mm: 1000.0,
                outer_diameter_mm: 2.14,
                bending_stiffness_nmm2: 715.7,
                stiffness_rel_uncertainty: 0.034,
            },
            wrist: Some(WristState {
                t_s: 1.2,
                angle_deg: 35.0,
                grasp: true,
                increment_deg: 20.0,
                valid: true,
            }),
            robot: Some(RobotSnapshot {
                insertion_mm: 120.5,
                rotation_deg: -30.0,
                target_insertion_mm: 125.0,
                target_rotation_deg: -30.0,
                interactive: true,
                held: Some("estimated force 2.60 N above the 2.50 N limit".into()),
                force_limit_n: Some(2.5),
            }),
            estimate_status: Some(EstimateStatus {
                state: "held".into(),
                reason: Some("shape: kinked".into()),
                insertion_force_n: 0.4,
                uncertainty_n: 0.05,
                frame_insertion_force_n: None,
            }),
            replay: Some(ReplayState {
                source: "session 3: bench run".into(),
                session_id: Some(3),
                position_s: 12.5,
                duration_s: 40.0,
                speed: 2.0,
                playing: true,
            }),
            recording: Some(RecordingState {
                session_id: 3,
                elapsed_s: 4.5,
            }),
            timing: Some(StageTiming {
                sensing_ms: 9.5,
                fit_ms: 2.0,
                estimate_ms: 4.5,
                capture_to_publish_ms: 17.0,
            }),
            contacts: vec![ContactState {
                s: 1.0,
                position_mm: [1.0, 2.0, 3.0],
                force_n: [0.0, 0.1, 0.0],
            }],
            cameras: vec![CameraPreview {
                camera: "left".into(),
                t_s: 12.0,
                width_px: 320,
                height_px: 180,
                segmented_px: 400,
                jpeg_base64: "/9j/".into(),
            }],
        }
    }

    #[test]
    fn snapshot_round_trips_through_json_with_snake_case_enums() {
        let snapshot = sample_snapshot();
        let json = serde_json::to_string(&snapshot).unwrap();
        assert!(json.contains("\"kind\":\"shape_sensor\""), "{json}");
        assert!(json.contains("\"status\":\"connected\""), "{json}");
        assert!(json.contains("\"source\":\"reference\""), "{json}");
        let back: Snapshot = serde_json::from_str(&json).unwrap();
        assert_eq!(back, snapshot);
        // A server without a robot may leave the field out.
        let without: serde_json::Value = serde_json::from_str(&json).unwrap();
        let mut without = without.as_object().unwrap().clone();
        without.remove("robot");
        let back: Snapshot = serde_json::from_value(without.into()).unwrap();
        assert_eq!(back.robot, None);
    }

    #[test]
    fn topics_parse_from_a_list_and_name_an_unknown_one() {
        assert_eq!(Topics::parse("").unwrap(), Topics::of(&Topic::DEFAULT));
        let chosen = Topics::parse("forces, session").unwrap();
        assert!(chosen.contains(Topic::Forces) && chosen.contains(Topic::Session));
        assert!(!chosen.contains(Topic::Shape));
        assert_eq!(Topics::parse(&chosen.to_query()).unwrap(), chosen);
        let error = Topics::parse("shape,camera").unwrap_err();
        assert!(
            error.contains("\"camera\"") && error.contains("session"),
            "{error}"
        );
    }

    #[test]
    fn a_client_receives_only_its_topics() {
        let mut snapshot = sample_snapshot();
        let forces_only = snapshot.for_topics(Topics::of(&[Topic::Forces]));
        assert!(forces_only.shape.is_none() && forces_only.contacts.is_empty());
        assert!(forces_only.devices.is_empty() && forces_only.robot.is_none());
        assert!(forces_only.recording.is_none() && forces_only.replay.is_none());
        assert_eq!(forces_only.forces, snapshot.forces);
        assert!(forces_only.estimate_status.is_some() && forces_only.timing.is_some());
        assert!(forces_only.cameras.is_empty());
        let cameras = snapshot.for_topics(Topics::of(&[Topic::Cameras]));
        assert_eq!(cameras.cameras, snapshot.cameras);
        assert!(cameras.shape.is_none() && cameras.forces.is_empty());
        // Alarms without devices: the interlock, the held estimate, and
        // only the faulted devices.
        snapshot.devices.push(DeviceState {
            id: "tormag".into(),
            status: DeviceStatus::Fault,
            ..snapshot.devices[0].clone()
        });
        let alarms = snapshot.for_topics(Topics::of(&[Topic::Alarms]));
        assert_eq!(alarms.devices.len(), 1);
        assert_eq!(alarms.devices[0].id, "tormag");
        assert!(alarms.robot.is_some() && alarms.estimate_status.is_some());
        assert!(alarms.forces.is_empty() && alarms.wrist.is_none());
        assert_eq!(snapshot.for_topics(Topics::all()), snapshot);
    }

    #[test]
    fn increments_rebuild_the_window() {
        let sample = |t_s: f64| ForceSample {
            t_s,
            insertion_force_n: t_s * 0.01,
            axial_force_n: 0.0,
            sigma_n: None,
        };
        let series = |id: &str, from: usize, to: usize| ForceSeries {
            id: id.into(),
            label: id.into(),
            source: ForceSource::Estimate,
            samples: (from..=to).map(|k| sample(k as f64 * 0.5)).collect(),
        };
        // The server's windows at two times: [0, 10] s, then [1.5, 11.5] s
        // with a series that was not there before.
        let mut first = sample_snapshot();
        first.forces = vec![series("balance", 0, 20)];
        let mut second = sample_snapshot();
        second.forces = vec![series("balance", 3, 23), series("icord", 22, 23)];
        let mut increment = second.clone();
        increment.forces_since(&first.newest_force_times_s());
        assert!(increment.forces_increment);
        assert_eq!(increment.forces[0].samples.len(), 3, "21, 22, 23");
        assert_eq!(increment.forces[1].samples.len(), 2, "a new series whole");
        let mut window = ForceWindow::default();
        window.complete(&mut first.clone());
        window.complete(&mut increment);
        assert!(!increment.forces_increment);
        assert_eq!(increment.forces, second.forces);
    }
}
