//! Scenarios: a scripted operator drives the robot to cannulate a target
//! from the femoral access, as a surgeon would under fluoroscopy: insert at
//! a few mm/s, turn the pre-curved tip towards where the path goes when it
//! points elsewhere (which happens at branch points), pull back and retry
//! when the tip enters the wrong branch. The operator sees the tip (the
//! rig's true state, as the surgeon sees it on the monitor); everything is
//! deterministic for a given seed (the seed varies the operator's speed,
//! reaction and aim).

use super::catheter_sim::{CatheterInPhantom, SimError, SimState};
use super::phantom::{nearest_index, Phantom, TargetSpec};
use crate::mini40::ReferenceSensor;
use crate::robot::Robot;
use devices::robot::wire::Command;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// The published targets (thesis Sec. 4.3.4).
pub const SCENARIOS: [&str; 3] = ["lsa", "bca", "aa"];

pub use devices::robot::controls::{RobotCommand, SharedTarget};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Advancing,
    /// Pulling back out of a wrong branch until the insertion is back to this.
    Retracting {
        until_tenth_mm: i64,
    },
    /// At the target: holding still.
    Arrived,
}

#[derive(Debug, Clone, PartialEq)]
pub struct OperatorConfig {
    /// Insertion speed on the way, mm/s.
    pub insertion_rate_mm_s: f64,
    /// Insertion speed in the last `approach_mm` before the target's ostium, mm/s.
    pub approach_rate_mm_s: f64,
    pub approach_mm: f64,
    /// Fastest rotation, deg/s.
    pub rotation_rate_deg_s: f64,
    /// The operator turns the tip when it points more than this away from the path, deg.
    pub tolerance_deg: f64,
    /// How far ahead along the path the operator aims, mm.
    pub lookahead_mm: f64,
    /// How deep into a wrong branch the tip goes before the operator notices, mm.
    pub wrong_branch_mm: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        OperatorConfig {
            insertion_rate_mm_s: 12.0,
            approach_rate_mm_s: 5.0,
            approach_mm: 50.0,
            rotation_rate_deg_s: 90.0,
            tolerance_deg: 20.0,
            lookahead_mm: 30.0,
            wrong_branch_mm: 10.0,
        }
    }
}

/// The scripted operator of one scenario.
pub struct Operator {
    pub id: String,
    pub target: TargetSpec,
    config: OperatorConfig,
    path: Vec<Vector3<f64>>,
    /// Arc length along `path` of each vertex, mm.
    path_arc: Vec<f64>,
    /// Arc length of the target vessel's ostium along the path, mm.
    ostium_arc_mm: f64,
    /// A point 15 mm into the target branch, what the operator aims at near it.
    entry_point: Vector3<f64>,
    target_vessel: usize,
    path_vessels: Vec<usize>,
    command: RobotCommand,
    pub phase: Phase,
    rng: StdRng,
    /// The operator's own speed factor and aim bias for this run.
    speed_factor: f64,
    aim_bias_deg: f64,
    pub retries: usize,
    /// Insertion and tip progress along the path when the tip last advanced, mm.
    last_progress: (f64, f64),
    /// Interactive mode: the console's target replaces the script.
    manual: Option<SharedTarget>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("unknown scenario `{0}` (valid: {list})", list = SCENARIOS.join(", "))]
    Unknown(String),
    #[error("the phantom has no target `{0}`")]
    NoTarget(String),
    #[error(transparent)]
    Sim(#[from] SimError),
}

impl Operator {
    pub fn new(
        phantom: &Phantom,
        id: &str,
        config: OperatorConfig,
        start: RobotCommand,
        seed: u64,
    ) -> Result<Operator, ScenarioError> {
        if !SCENARIOS.contains(&id) && !phantom.spec.targets.contains_key(id) {
            return Err(ScenarioError::Unknown(id.into()));
        }
        let target = phantom
            .spec
            .targets
            .get(id)
            .cloned()
            .ok_or_else(|| ScenarioError::NoTarget(id.into()))?;
        let path = phantom.path_polyline(&target);
        let mut path_arc = vec![0.0];
        for w in path.windows(2) {
            path_arc.push(path_arc.last().unwrap() + (w[1] - w[0]).norm());
        }
        let target_vessel = phantom.vessel_index(&target.vessel).expect("validated");
        let ostium = phantom.centerlines[target_vessel][0];
        let ostium_arc_mm = path_arc[nearest_index(&path, &ostium)];
        let entry_point = path[path_arc
            .partition_point(|&a| a < ostium_arc_mm + 15.0)
            .min(path.len() - 1)];
        let path_vessels = target
            .path
            .iter()
            .filter_map(|n| phantom.vessel_index(n))
            .collect();
        let mut rng = StdRng::seed_from_u64(seed);
        let speed_factor: f64 = 1.0 + 0.15 * Normal::new(0.0, 1.0).unwrap().sample(&mut rng);
        let aim_bias_deg: f64 = 8.0 * Normal::new(0.0, 1.0).unwrap().sample(&mut rng);
        Ok(Operator {
            id: id.into(),
            target,
            config,
            path,
            path_arc,
            ostium_arc_mm,
            entry_point,
            target_vessel,
            path_vessels,
            command: start,
            phase: Phase::Advancing,
            rng,
            speed_factor: speed_factor.clamp(0.6, 1.4),
            aim_bias_deg,
            retries: 0,
            last_progress: (start.insertion_mm, 0.0),
            manual: None,
        })
    }

    /// Where the tip is along the planned path, mm from the port.
    fn arc_of(&self, p: &Vector3<f64>) -> f64 {
        self.path_arc[nearest_index(&self.path, p)]
    }

    fn point_at(&self, arc: f64) -> Vector3<f64> {
        let k = self
            .path_arc
            .partition_point(|&a| a < arc)
            .clamp(1, self.path.len() - 1);
        let (a0, a1) = (self.path_arc[k - 1], self.path_arc[k]);
        let f = ((arc - a0) / (a1 - a0).max(1e-9)).clamp(0.0, 1.0);
        self.path[k - 1] + (self.path[k] - self.path[k - 1]) * f
    }

    /// Interactive mode: the robot follows `target` (set from the console)
    /// instead of the script; the run never ends by itself.
    pub fn manual(mut self, target: SharedTarget) -> Operator {
        self.manual = Some(target);
        self
    }

    pub fn is_manual(&self) -> bool {
        self.manual.is_some()
    }

    /// Whether the tip has reached the target depth.
    pub fn arrived(&self) -> bool {
        self.phase == Phase::Arrived
    }

    /// The next robot command after `dt_s` given what the operator sees.
    pub fn command(
        &mut self,
        dt_s: f64,
        sim: &CatheterInPhantom,
        phantom: &Phantom,
    ) -> RobotCommand {
        let tip = sim.tip_mm();
        if let Some(target) = &self.manual {
            self.command = target.get();
            return self.command;
        }
        if let Some(depth) = phantom.depth_in_vessel(self.target_vessel, &tip) {
            if depth >= self.target.depth_mm {
                self.phase = Phase::Arrived;
            }
        }
        match self.phase {
            Phase::Arrived => return self.command,
            Phase::Retracting { until_tenth_mm } => {
                let until = until_tenth_mm as f64 / 10.0;
                self.command.insertion_mm = (self.command.insertion_mm
                    - 2.0 * self.config.insertion_rate_mm_s * dt_s)
                    .max(until);
                if self.command.insertion_mm <= until {
                    self.phase = Phase::Advancing;
                    // Try the other side this time.
                    self.command.rotation_deg += 90.0 + self.rng.random_range(0.0..90.0);
                }
                return self.command;
            }
            Phase::Advancing => {}
        }
        // In a branch that is not on the path?
        let wrong = (0..phantom.centerlines.len())
            .filter(|v| !self.path_vessels.contains(v))
            .any(|v| {
                phantom
                    .depth_in_vessel(v, &tip)
                    .is_some_and(|d| d > self.config.wrong_branch_mm)
                    && !self
                        .path_vessels
                        .iter()
                        .any(|&p| phantom.depth_in_vessel(p, &tip).is_some())
            });
        if wrong {
            self.retries += 1;
            let back = (self.command.insertion_mm - 40.0).max(sim.config.node_spacing_mm * 4.0);
            self.last_progress = (back, self.arc_of(&tip) - 40.0);
            self.phase = Phase::Retracting {
                until_tenth_mm: (back * 10.0) as i64,
            };
            return self.command;
        }
        let tip_arc = self.arc_of(&tip);
        // Pushing without the tip advancing (caught on a wall or an ostium):
        // the operator sees the catheter bow and pulls back to re-aim.
        if tip_arc > self.last_progress.1 + 3.0 {
            self.last_progress = (self.command.insertion_mm, tip_arc);
        } else if self.command.insertion_mm - self.last_progress.0 > 25.0 {
            self.retries += 1;
            let back = (self.command.insertion_mm - 30.0).max(sim.config.node_spacing_mm * 4.0);
            self.last_progress = (back, tip_arc - 30.0);
            self.phase = Phase::Retracting {
                until_tenth_mm: (back * 10.0) as i64,
            };
            return self.command;
        }
        let near = self.ostium_arc_mm - tip_arc < self.config.approach_mm;
        // On the way, aim along the path; near the target's ostium, at the
        // branch itself.
        let aim = if near && tip_arc < self.ostium_arc_mm + self.config.lookahead_mm {
            self.entry_point
        } else {
            self.point_at(tip_arc + self.config.lookahead_mm)
        };
        let ahead = aim - tip;
        let t = sim.tip_direction();
        let want = ahead - t * t.dot(&ahead);
        if want.norm() > 1e-6 {
            let bend = sim.tip_bend_direction();
            let want = want.normalize();
            // After a failed attempt the operator tries another angle.
            const SWEEP_DEG: [f64; 5] = [0.0, 40.0, -40.0, 80.0, -80.0];
            let error_deg = bend
                .cross(&want)
                .dot(&t)
                .atan2(bend.dot(&want))
                .to_degrees()
                + self.aim_bias_deg
                + SWEEP_DEG[self.retries % SWEEP_DEG.len()];
            if error_deg.abs() > self.config.tolerance_deg {
                let max = self.config.rotation_rate_deg_s * dt_s;
                self.command.rotation_deg += error_deg.clamp(-max, max);
            }
        }
        let rate = if near {
            self.config.approach_rate_mm_s
        } else {
            self.config.insertion_rate_mm_s
        } * self.speed_factor;
        self.command.insertion_mm += rate * dt_s;
        self.command
    }
}

/// One scenario run: the catheter, the operator and the reference sensor
/// stepped at the camera rate.
pub struct ScenarioRun {
    pub sim: CatheterInPhantom,
    pub operator: Operator,
    pub reference: ReferenceSensor,
    /// The patient robot between the operator's commands and the catheter.
    pub robot: Box<dyn RobotAxes>,
    pub t_s: f64,
    pub dt_s: f64,
}

/// The patient robot as the rig drives it: position commands in, encoder
/// positions out.
pub trait RobotAxes: Send {
    /// Sends `command` and advances `dt_s`; returns the encoder positions.
    fn drive(&mut self, command: RobotCommand, dt_s: f64) -> RobotCommand;
}

/// The simulated robot stepped in process (for `simulate`, which runs
/// faster than real time): its PID axes at 1 kHz.
pub struct InProcessRobot {
    robot: Robot,
    seq: u32,
}

impl InProcessRobot {
    pub fn new(at: RobotCommand) -> InProcessRobot {
        InProcessRobot {
            robot: Robot::new(at.insertion_mm, at.rotation_deg),
            seq: 0,
        }
    }
}

impl RobotAxes for InProcessRobot {
    fn drive(&mut self, command: RobotCommand, dt_s: f64) -> RobotCommand {
        self.seq += 1;
        self.robot.handle(Command::Move {
            seq: self.seq,
            insertion_mm: command.insertion_mm,
            rotation_deg: command.rotation_deg,
        });
        for _ in 0..(dt_s * 1e3).round().max(1.0) as usize {
            self.robot.step(1e-3);
        }
        RobotCommand {
            insertion_mm: self.robot.insertion.encoder(),
            rotation_deg: self.robot.rotation.encoder(),
        }
    }
}

/// One frame of a run.
#[derive(Debug, Clone)]
pub struct RunFrame {
    pub t_s: f64,
    /// What the operator asked for.
    pub command: RobotCommand,
    /// Where the robot's encoders say it is (what the catheter got).
    pub robot: RobotCommand,
    pub state: SimState,
    /// The reference sensor's reading of the force on the phantom, N.
    pub reference_n: Vector3<f64>,
}

impl ScenarioRun {
    pub fn new(
        sim: CatheterInPhantom,
        id: &str,
        config: OperatorConfig,
        rate_hz: f64,
        seed: u64,
    ) -> Result<ScenarioRun, ScenarioError> {
        let start = RobotCommand {
            insertion_mm: sim.inserted_mm(),
            rotation_deg: sim.rotation_deg(),
        };
        let operator = Operator::new(&sim.phantom, id, config, start, seed)?;
        Ok(ScenarioRun {
            sim,
            operator,
            reference: ReferenceSensor::mini40(seed),
            robot: Box::new(InProcessRobot::new(start)),
            t_s: 0.0,
            dt_s: 1.0 / rate_hz,
        })
    }

    /// The same run with another robot (the serial one in `serve`).
    pub fn with_robot(mut self, robot: Box<dyn RobotAxes>) -> ScenarioRun {
        self.robot = robot;
        self
    }

    /// Advances one frame.
    pub fn next_frame(&mut self) -> Result<RunFrame, ScenarioError> {
        self.t_s += self.dt_s;
        let phantom = self.sim.phantom.clone();
        let command = self.operator.command(self.dt_s, &self.sim, &phantom);
        let robot = self.robot.drive(command, self.dt_s);
        let state = self.sim.step(robot.insertion_mm, robot.rotation_deg)?;
        let reference_n = self.reference.read(&state.phantom_force_n);
        Ok(RunFrame {
            t_s: self.t_s,
            command,
            robot,
            state,
            reference_n,
        })
    }
}
