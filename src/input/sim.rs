//! The scripted input source (`--input sim`): the bench's simulated participant
//! (`sim::participant`) driving a live session in real time. It sends what a real device sends,
//! on the same stream and at the same cadence — connected, a stick every
//! [`REPORT_PERIOD`](super::REPORT_PERIOD) (the watchdog's heartbeat), the D-pad and X, and on
//! the questionnaire the screens' commands (choose and confirm) — so the watchdog, the
//! dead-man and the rules on fresh input treat it as they treat a person's device. What it
//! sees of the session is the runtime's latest picture of it ([`Sight`]), drawn every control
//! period; it never touches the session itself.

use super::{Command, InputEvent, Ui};
use crate::arm::ArmState;
use crate::core::action::PitchConvention;
use crate::core::task::PlanStep;
use crate::core::{Mode, Pose, Stick, Time};
use crate::session::{InputSource, Method, Phase, Session};
use crate::sim::participant::{Act, Participant, ParticipantConfig, Sees};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedSender;

/// The scripted participant's settings and its view of the session, shared by the runtime
/// (which draws the picture) and the source (which reads it).
#[derive(Debug, Clone)]
pub struct Scripted {
    /// Seeds the participant's choices (each trial's draws start from it and the trial).
    pub seed: u64,
    /// The config's pitch convention, as the bench's participant gets it.
    pub pitch: PitchConvention,
    pub sight: Sight,
}

impl Scripted {
    pub fn new(seed: u64, pitch: PitchConvention) -> Scripted {
        Scripted {
            seed,
            pitch,
            sight: Sight::default(),
        }
    }
}

/// The runtime's latest picture of what the participant faces.
#[derive(Debug, Clone, Default)]
pub struct Sight(Arc<Mutex<Picture>>);

/// What the participant faces: nothing to do (the study screen), a trial, the questionnaire.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum Picture {
    #[default]
    Idle,
    Trial(Box<TrialPicture>),
    Questionnaire,
}

/// A trial as the participant sees it at one control period.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialPicture {
    /// Which trial of the process this is (a new one starts a new participant's plan).
    pub trial_run: u64,
    pub task: String,
    pub plan: Vec<PlanStep>,
    pub method: Method,
    pub trial: u32,
    /// The trial runs (started, not ended): only then does the participant push.
    pub running: bool,
    /// The session's clock.
    pub now: Time,
    /// Motion waits for the stick to come back to neutral (a safety stop, the e-stop).
    pub held_back: bool,
    pub arm: Option<ArmState>,
    pub mode: Mode,
    pub objects: Vec<(String, Pose)>,
}

impl Sees for TrialPicture {
    fn arm_state(&self) -> Option<&ArmState> {
        self.arm.as_ref()
    }
    fn mode(&self) -> Mode {
        self.mode
    }
    fn object_pose(&self, name: &str) -> Option<Pose> {
        self.objects
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| *p)
    }
}

impl Sight {
    fn set(&self, picture: Picture) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = picture;
    }

    fn get(&self) -> Picture {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The trial `trial_run` at this control period.
    pub fn trial(&self, trial_run: u64, session: &Session) {
        let task = session.task();
        self.set(Picture::Trial(Box::new(TrialPicture {
            trial_run,
            task: task.name.clone(),
            plan: task.plan.clone(),
            method: session.method(),
            trial: session.trial().unwrap_or(1),
            running: session.phase() == Phase::Running,
            now: session.now(),
            held_back: session.held_back(),
            arm: session.arm_state().cloned(),
            mode: session.mode(),
            objects: session
                .scene()
                .objects()
                .iter()
                .map(|o| (o.name.clone(), o.pose))
                .collect(),
        })));
    }

    pub fn questionnaire(&self) {
        self.set(Picture::Questionnaire);
    }

    pub fn idle(&self) {
        self.set(Picture::Idle);
    }
}

/// How long the scripted participant takes over each questionnaire press.
const ANSWER_PERIOD: Duration = Duration::from_millis(300);

/// The name the source connects with.
pub fn name(seed: u64) -> String {
    format!("simulated participant (seed {seed})")
}

/// Starts the source on its own thread; it ends when the stream's receiver is dropped.
pub fn spawn(scripted: Scripted, tx: UnboundedSender<InputEvent>) {
    let started = std::thread::Builder::new()
        .name("lams-input-sim".into())
        .spawn(move || run(scripted, tx));
    if let Err(e) = started {
        tracing::warn!("no simulated participant: {e}");
    }
}

fn run(s: Scripted, tx: UnboundedSender<InputEvent>) {
    let src = InputSource::Script;
    // Its first reading is at rest, as a device's is when nobody touches it as it connects
    // (the session refuses a source whose first reading pushes).
    let arrival = [
        InputEvent::Connected(src, name(s.seed)),
        InputEvent::Stick(src, Stick::NEUTRAL),
    ];
    if arrival.into_iter().any(|ev| tx.send(ev).is_err()) {
        return;
    }
    let mut person = Person::new(&s);
    let t0 = Instant::now();
    let mut next = t0;
    loop {
        for ev in person.step(&s.sight.get(), t0.elapsed()) {
            if tx.send(ev).is_err() {
                return;
            }
        }
        next += super::REPORT_PERIOD;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            // Fell behind (a loaded machine): report from now on, as a device's next read does.
            next = now;
        }
    }
}

/// The scripted participant between the pictures: the trial's person and plan, and how far it
/// is with the questionnaire.
struct Person {
    seed: u64,
    pitch: PitchConvention,
    /// The trial it is doing (by [`TrialPicture::trial_run`]) and the person doing it.
    trial: Option<(u64, Participant)>,
    /// Down presses still to make on this question before confirming, and when it last pressed.
    downs: Option<u32>,
    last_press: Option<Duration>,
    rng: u64,
}

impl Person {
    fn new(s: &Scripted) -> Person {
        Person {
            seed: s.seed,
            pitch: s.pitch,
            trial: None,
            downs: None,
            last_press: None,
            rng: crate::core::splitmix64(&mut { s.seed }).max(1),
        }
    }

    /// What the source sends this period, facing `picture` at `elapsed` (its own clock).
    fn step(&mut self, picture: &Picture, elapsed: Duration) -> Vec<InputEvent> {
        let src = InputSource::Script;
        let neutral = InputEvent::Stick(src, Stick::NEUTRAL);
        match picture {
            Picture::Idle => {
                self.downs = None;
                vec![neutral]
            }
            Picture::Questionnaire => {
                let mut out = self
                    .answer(elapsed)
                    .map_or_else(Vec::new, |ui| vec![InputEvent::Ui(src, ui)]);
                out.push(neutral);
                out
            }
            Picture::Trial(t) => {
                self.downs = None;
                if self
                    .trial
                    .as_ref()
                    .is_none_or(|(run, _)| *run != t.trial_run)
                {
                    let cfg = ParticipantConfig {
                        seed: self.seed ^ (t.trial as u64 * 7919) ^ task_seed(&t.task),
                        pitch: self.pitch,
                        trial: t.trial,
                        ..ParticipantConfig::default()
                    };
                    self.trial =
                        Some((t.trial_run, Participant::new(t.plan.clone(), t.method, cfg)));
                }
                let Some((_, p)) = self.trial.as_mut() else {
                    return vec![neutral];
                };
                if !t.running {
                    return vec![neutral];
                }
                match p.decide(t.now, &**t) {
                    // The arm was stopped under it (the watchdog, a stop): it lets go, as a person
                    // does, and pushes again once the session moves again.
                    Act::Stick(_) if t.held_back => vec![neutral],
                    Act::Stick(st) => vec![InputEvent::Stick(src, st)],
                    Act::DPad(d) => vec![InputEvent::Command(src, Command::DPad(d)), neutral],
                    Act::CycleGroup => vec![InputEvent::Command(src, Command::CycleGroup), neutral],
                    Act::Done => vec![neutral],
                }
            }
        }
    }

    /// The questionnaire's next press, if one is due: on each question a few presses down
    /// (drawn), then confirm; on the comment, confirm (no comment).
    fn answer(&mut self, elapsed: Duration) -> Option<Ui> {
        if self
            .last_press
            .is_some_and(|t| elapsed.saturating_sub(t) < ANSWER_PERIOD)
        {
            return None;
        }
        self.last_press = Some(elapsed);
        let downs = *self
            .downs
            .get_or_insert_with(|| (crate::core::splitmix64(&mut self.rng) % 3) as u32);
        if downs > 0 {
            self.downs = Some(downs - 1);
            Some(Ui::Down)
        } else {
            self.downs = None;
            Some(Ui::Confirm)
        }
    }
}

/// A task's part of the participant's seed, so its tasks' trials differ.
fn task_seed(task: &str) -> u64 {
    task.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_questionnaire_is_answered_by_presses_down_then_confirm_at_the_press_period() {
        let s = Scripted::new(3, PitchConvention::default());
        let mut p = Person::new(&s);
        let mut uis = Vec::new();
        for i in 0..200u64 {
            for ev in p.step(&Picture::Questionnaire, Duration::from_millis(20 * i)) {
                if let InputEvent::Ui(_, ui) = ev {
                    uis.push((i, ui));
                }
            }
        }
        // One press per ANSWER_PERIOD (15 periods of 20 ms), never faster.
        assert!(uis.windows(2).all(|w| w[1].0 - w[0].0 >= 15), "{uis:?}");
        let confirms = uis.iter().filter(|(_, u)| *u == Ui::Confirm).count();
        assert!(confirms >= 4, "{uis:?}");
        assert!(uis.iter().all(|(_, u)| matches!(u, Ui::Down | Ui::Confirm)));
        // Every period still carries the heartbeat.
        let beats = p.step(&Picture::Idle, Duration::from_secs(9));
        assert_eq!(
            beats,
            vec![InputEvent::Stick(InputSource::Script, Stick::NEUTRAL)]
        );
    }
}
