//! The view model: the immutable snapshot of everything the screen shows. The session builds
//! it (`Session::view`) and the runtime adds what only it knows (the help overlay); rendering
//! only reads it.

use super::{InputSource, Session};
use crate::core::{Direction, Initiator, Mode, Time};
use std::time::Duration;

/// How long a changed direction stays highlighted.
pub const HIGHLIGHT: Duration = Duration::from_secs(1);

/// A direction whose mapping changed recently, and who changed it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Highlight {
    pub initiator: Initiator,
    /// When the change happened; the highlight fades out 1 s later.
    pub at: Time,
}

#[derive(Debug, Clone, PartialEq)]
pub enum LinkStatus {
    Connected,
    Connecting,
    Lost(String),
}

/// Why the arm is not moving, when it is not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionState {
    /// Moving on a fresh stick command.
    Moving,
    /// Stick neutral.
    Idle,
    /// Stopped by the command watchdog (no fresh input in time).
    Watchdog,
    /// Stopped because the input device was lost.
    InputLost,
    /// Emergency stop engaged; latched until released (Enter or the gamepad's Start).
    EStop,
}

#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// The session clock, for fading highlights.
    pub now: Time,
    /// Task title, e.g. "Water pouring".
    pub task: String,
    /// Study layout index (0-based, shown as is).
    pub layout: usize,
    pub trial: Option<u32>,
    /// Method name as the user chose it: "manual", "grouped", … .
    pub method: String,
    pub mode: Mode,
    /// Per direction, in `Direction::ALL` order.
    pub highlights: [Option<Highlight>; 4],
    /// Directions changed with the D-pad since the last movement (not yet counted).
    pub pending: [bool; 4],
    /// How far the stick pushes each direction right now (0 to 1), `Direction::ALL` order.
    pub pushed: [f64; 4],
    /// The study's metric: manual switches so far in this trial.
    pub switches: u32,
    /// The name of the object in the gripper, if any.
    pub held: Option<String>,
    /// End-effector pose as Kinova reports it: x, y, z in cm, theta_x/y/z in degrees.
    pub pose: [f64; 6],
    /// Gripper position, 0 = open, 1 = closed.
    pub gripper: f64,
    pub motion: MotionState,
    /// E.g. "simulated Gen3".
    pub arm: String,
    pub link: LinkStatus,
    /// Input devices in use, e.g. ["keyboard", "Xbox Wireless Controller"].
    pub inputs: Vec<String>,
    /// The rule panel's lines: the learned rules in prompt order (empty until an LLM method
    /// learns some), or what the method shows there instead (the heuristic's plan, memory's
    /// remembered corrections).
    pub rules: Vec<String>,
    /// The task's success condition holds.
    pub success: bool,
    /// A one-line message for the status bar (the last notable thing that happened).
    pub message: Option<String>,
    /// The key-help overlay is open.
    pub help: bool,
    /// The LLM predictor's state, for methods that have one.
    pub predictor: Option<PredictorView>,
    /// Faults the arm reports; Enter (the gamepad's Start) clears them.
    pub faults: Vec<String>,
    /// The objects on the table, for the experimenter's top-down sketch.
    pub objects: Vec<ObjectView>,
    /// The gripper's pointing direction seen from above (x forward, y left; zero when it
    /// points straight down).
    pub heading: [f64; 2],
}

/// An object as the sketch shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectView {
    pub name: String,
    /// Position in cm, base frame.
    pub x: f64,
    pub y: f64,
    pub held: bool,
}

/// What the screen shows of the LLM predictor.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PredictorView {
    /// A mode request is out since then.
    pub querying_since: Option<Time>,
    /// Time the last answer took.
    pub last_latency: Option<Duration>,
    /// The last failure (a call that failed, or a direction that could not be read).
    pub last_error: Option<String>,
    /// Directions the last answer did not cover (they kept their mapping).
    pub unread: Vec<Direction>,
    /// Requests made so far (mode and rules).
    pub calls: u32,
    /// Where the predictor runs, e.g. "gpt-4o at 127.0.0.1:8080", or why there is none.
    pub endpoint: String,
}

impl Session {
    pub fn view(&self) -> View {
        let pending = Direction::ALL.map(|d| self.mode.get(d) != self.committed.get(d));
        let pose = self.arm.as_ref().map_or(self.setup.task.start, |a| a.pose);
        View {
            now: self.now,
            task: self.setup.task.title.clone(),
            layout: self.setup.layout,
            trial: self.setup.trial,
            method: self.switcher.method().to_string(),
            mode: self.mode,
            highlights: self
                .highlights
                .map(|h| h.filter(|h| self.now.saturating_sub(h.at) < HIGHLIGHT)),
            pending,
            pushed: self.effective.per_direction(),
            switches: self.switches,
            held: self.scene.held().map(|o| o.name.clone()),
            pose: pose.to_kinova(),
            gripper: self
                .arm
                .as_ref()
                .map_or(self.setup.task.start_gripper, |a| a.gripper),
            motion: self.motion,
            arm: self.setup.arm.clone(),
            link: self.link.clone(),
            inputs: InputSource::ALL
                .iter()
                .flat_map(|s| {
                    self.inputs
                        .iter()
                        .filter(move |(src, _)| src == s)
                        .map(|(_, n)| n.clone())
                })
                .collect(),
            rules: self.switcher.panel_lines(),
            success: self.success,
            message: self.message.clone(),
            help: false,
            faults: self
                .arm
                .as_ref()
                .map(|a| a.faults.clone())
                .unwrap_or_default(),
            objects: self
                .scene
                .objects()
                .iter()
                .map(|o| {
                    let p = o.pose.position_cm();
                    ObjectView {
                        name: o.name.clone(),
                        x: p.x,
                        y: p.y,
                        held: o.held,
                    }
                })
                .collect(),
            heading: {
                let z = pose.tool_axis(2);
                [z.x, z.y]
            },
            predictor: self.switcher.prefetches_or_asks().then(|| PredictorView {
                endpoint: self.setup.predictor.clone(),
                ..self.predictor.clone()
            }),
        }
    }
}
