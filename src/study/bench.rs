//! `lams bench`: a simulated study. Simulated participants run the real session — the same
//! methods, grounding, prompts and learning — against the simulated arm in virtual time, trial
//! after trial, writing ordinary session logs; the study's table and figure then come from
//! those logs exactly as `lams report` makes them.

use crate::core::learning::Learning;
use crate::core::prompt::Prompt;
use crate::core::selection::Prediction;
use crate::core::task::Task;
use crate::core::{Action, Stick};
use crate::llm::LlmClient;
use crate::report::{ReportOptions, ReportSummary};
use crate::session::methods::{self, Method, MethodError, MethodSetup};
use crate::session::record::{LogHeader, LogSettings};
use crate::session::{Event, InputSource, LlmFailure, Setup};
use crate::store::config::Config;
use crate::store::session_log::SessionLog;
use crate::study::lockstep::{Lockstep, Responder};
use crate::study::participant::{Act, Participant, ParticipantConfig};
use crate::study::plan::participant_id;
use crate::study::population::Population;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Which LLM the LLM methods ask.
pub enum BenchLlm {
    /// A server (real numbers): each call is made and waited for; the virtual clock counts
    /// the latency the call really took.
    Server(Box<LlmClient>),
    /// An instant mock that always answers the mode the participant needs (for speed and for
    /// checking the counting).
    Oracle,
    /// None: LLM methods keep their mode.
    None,
}

pub struct BenchOptions {
    pub tasks: Vec<Task>,
    pub methods: Vec<Method>,
    pub participants: usize,
    pub trials: u32,
    /// Layouts by trial (trial t uses `layouts[(t - 1) % len]`).
    pub layouts: Vec<usize>,
    pub out: PathBuf,
    /// What every participant shares (seed, deadzone), and, without a population, everything.
    pub participant: ParticipantConfig,
    /// Each participant's parameters drawn from this, if given.
    pub population: Option<Population>,
    pub llm: BenchLlm,
    pub config: Config,
    pub setup: MethodSetup,
    /// Longest a trial may run, in virtual time.
    pub limit: Duration,
}

/// The outcome of one simulated trial.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrialOutcome {
    pub participant: String,
    pub task: String,
    pub method: Method,
    pub trial: u32,
    pub layout: usize,
    pub success: bool,
    pub switches: u32,
    pub seconds: f64,
}

pub struct BenchSummary {
    pub outcomes: Vec<TrialOutcome>,
    pub report: ReportSummary,
    /// Time the trials took: CPU time, or with a server, waiting for it included.
    pub cpu: Duration,
    /// With a server: how long each call took, by kind, in the order made (a rule-writing
    /// call superseded by a newer correction included: it took its time all the same).
    pub latencies: Option<Latencies>,
}

/// The server's answer times over a bench.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Latencies {
    pub predictions: Vec<Duration>,
    pub rule_writes: Vec<Duration>,
}

impl Latencies {
    /// "12 predictions: median 0.75 s, 90th percentile 1.60 s, slowest 1.86 s".
    pub fn describe(calls: &[Duration], what: &str) -> String {
        if calls.is_empty() {
            return format!("no {what}");
        }
        let mut v = calls.to_vec();
        v.sort_unstable();
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize].as_secs_f64();
        format!(
            "{} {what}: median {:.2} s, 90th percentile {:.2} s, slowest {:.2} s",
            v.len(),
            at(0.5),
            at(0.9),
            at(1.0)
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Method(#[from] MethodError),
    #[error(transparent)]
    Task(#[from] crate::core::task::TaskError),
    #[error("cannot write the session logs in {path}: {source}")]
    Log {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Report(#[from] crate::report::ReportError),
    #[error("task '{0}' has no [[plan]] for the simulated participant")]
    NoPlan(String),
}

/// Answers with a real server: each call is made and waited for, and the virtual clock counts
/// the time it really took.
pub struct Server {
    client: LlmClient,
    rt: tokio::runtime::Runtime,
    /// Every call made, answered or not, used or superseded.
    pub latencies: Latencies,
}

impl Server {
    pub fn new(client: LlmClient) -> std::io::Result<Server> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        Ok(Server {
            client,
            rt,
            latencies: Latencies::default(),
        })
    }
}

impl Responder for Server {
    fn predict(&mut self, prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        let start = Instant::now();
        let r = self
            .rt
            .block_on(crate::llm::predict::predict(&self.client, prompt))
            .map_err(LlmFailure::from);
        let took = start.elapsed();
        self.latencies.predictions.push(took);
        (took, r)
    }

    fn write_rules(&mut self, prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        let start = Instant::now();
        let r = self
            .rt
            .block_on(crate::llm::predict::write_rules(&self.client, prompt))
            .map_err(LlmFailure::from);
        let took = start.elapsed();
        self.latencies.rule_writes.push(took);
        (took, r)
    }
}

struct Answers {
    server: Option<Server>,
    oracle: bool,
    wanted: Arc<Mutex<Option<Action>>>,
}

/// The answers, shared by every trial's lockstep.
struct Shared(Arc<Mutex<Answers>>);

impl Responder for Shared {
    fn predict(&mut self, prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .predict(prompt)
    }
    fn write_rules(&mut self, prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .write_rules(prompt)
    }
}

impl Responder for Answers {
    fn predict(&mut self, prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        if self.oracle {
            let mut p = Prediction::default();
            if let Some(a) = *self.wanted.lock().unwrap_or_else(|e| e.into_inner()) {
                p.set_certain(a);
            }
            return (Duration::ZERO, Ok(p));
        }
        match self.server.as_mut() {
            Some(s) => s.predict(prompt),
            None => (
                Duration::ZERO,
                Err(LlmFailure::no_llm("no LLM in this bench")),
            ),
        }
    }

    fn write_rules(&mut self, prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        if self.oracle {
            return (
                Duration::ZERO,
                Err(LlmFailure::no_llm("the oracle writes no rules")),
            );
        }
        match self.server.as_mut() {
            Some(s) => s.write_rules(prompt),
            None => (
                Duration::ZERO,
                Err(LlmFailure::no_llm("no LLM in this bench")),
            ),
        }
    }
}

/// Simulated participants and the LLM they meet, for one trial at a time: what the bench runs
/// in a loop, and what a study run by simulated participants runs trial by trial.
pub struct Simulator {
    answers: Arc<Mutex<Answers>>,
    wanted: Arc<Mutex<Option<Action>>>,
    pub config: Config,
    pub setup: MethodSetup,
    pub participant: ParticipantConfig,
    /// Each participant's parameters drawn from this, if given.
    pub population: Option<Population>,
    /// Longest a trial may run, in virtual time.
    pub limit: Duration,
}

/// One simulated trial: the rig after the trial ended (its records, prompts and what the
/// method saved).
pub struct SimulatedTrial {
    pub rig: Lockstep,
}

impl SimulatedTrial {
    /// What the method learned by the end of the trial, if it saved anything.
    pub fn learning(&self) -> Option<&Learning> {
        self.rig.saved.last()
    }

    /// Writes the trial's session log (its header, prompts and records) into `log`.
    pub fn write(&self, log: &mut SessionLog) -> std::io::Result<()> {
        for (_, prompt) in &self.rig.prompts {
            log.prompt(0, prompt)?;
        }
        for r in &self.rig.logs {
            log.record(r)?;
        }
        Ok(())
    }
}

impl Simulator {
    pub fn new(
        llm: BenchLlm,
        config: Config,
        setup: MethodSetup,
        participant: ParticipantConfig,
        limit: Duration,
    ) -> Simulator {
        let (client, oracle) = match llm {
            BenchLlm::Server(c) => (Some(*c), false),
            BenchLlm::Oracle => (None, true),
            BenchLlm::None => (None, false),
        };
        let wanted: Arc<Mutex<Option<Action>>> = Arc::default();
        let answers = Arc::new(Mutex::new(Answers {
            server: client.and_then(|c| Server::new(c).ok()),
            oracle,
            wanted: wanted.clone(),
        }));
        Simulator {
            answers,
            wanted,
            config,
            setup,
            participant,
            population: None,
            limit,
        }
    }

    /// Participants drawn from `population` (each their own person), not all alike.
    pub fn with_population(mut self, population: Option<Population>) -> Simulator {
        self.population = population;
        self
    }

    /// Participant `p`'s parameters (0-based) in `trial`.
    pub fn person(&self, p: usize, trial: u32) -> ParticipantConfig {
        let person = match &self.population {
            Some(pop) => pop.person(p, self.participant.seed, &self.participant),
            None => self.participant,
        };
        ParticipantConfig {
            seed: self.participant.seed ^ (p as u64 * 7919 + trial as u64),
            pitch: self.config.speeds.pitch,
            trial,
            ..person
        }
    }

    /// Participant number `p` (0-based) does `trial` of `task` on `layout` with `method`,
    /// starting from what the method learned before (`learning`); the trial ends as the
    /// experimenter would end it.
    pub fn trial(
        &self,
        p: usize,
        task: &Task,
        method: Method,
        trial: u32,
        layout: usize,
        learning: Learning,
    ) -> Result<SimulatedTrial, BenchError> {
        let setup = MethodSetup {
            learning,
            subtasks: task.subtasks.clone(),
            ..self.setup.clone()
        };
        let switcher = methods::method(method, &setup)?;
        let mut s = Setup::new(task.clone(), layout, &self.config);
        s.trial = Some(trial);
        let mut rig = Lockstep::simulated(s, switcher, &self.config)?
            .with_responder(Box::new(Shared(self.answers.clone())));
        let mut sim = Participant::new(task.plan.clone(), method, self.person(p, trial));
        drive(&mut rig, &mut sim, &self.wanted, self.limit);
        rig.send(Event::Experimenter(crate::session::Command::EndTrial));
        Ok(SimulatedTrial { rig })
    }

    /// With a server: how long its calls took.
    pub fn latencies(&self) -> Option<Latencies> {
        let answers = self.answers.lock().unwrap_or_else(|e| e.into_inner());
        answers.server.as_ref().map(|s| s.latencies.clone())
    }
}

/// Runs the study; `progress(done, total)` after each trial.
pub fn run(
    opts: BenchOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<BenchSummary, BenchError> {
    for t in &opts.tasks {
        if t.plan.is_empty() {
            return Err(BenchError::NoPlan(t.name.clone()));
        }
    }
    let logs = opts.out.join("logs");
    let total = opts.participants * opts.tasks.len() * opts.methods.len() * opts.trials as usize;
    let settings = opts.config.log_settings();
    let sim = Simulator::new(
        opts.llm,
        opts.config,
        opts.setup,
        opts.participant,
        opts.limit,
    )
    .with_population(opts.population);
    let mut outcomes = Vec::new();
    let cpu = Instant::now();
    for p in 0..opts.participants {
        let pid = participant_id(p);
        for task in &opts.tasks {
            for &method in &opts.methods {
                // What the method learns carries over between a participant's trials of a task.
                let mut learning = Learning::default();
                for trial in 1..=opts.trials {
                    let layout = opts.layouts[(trial as usize - 1) % opts.layouts.len().max(1)];
                    let done = sim.trial(p, task, method, trial, layout, learning.clone())?;
                    if let Some(l) = done.learning() {
                        learning = l.clone();
                    }
                    let header = LogHeader {
                        participant: pid.clone(),
                        task: task.name.clone(),
                        layout,
                        trial: Some(trial),
                        method,
                    };
                    write_log(&logs, &header, &settings, &done)?;
                    let rig = &done.rig;
                    outcomes.push(TrialOutcome {
                        participant: pid.clone(),
                        task: task.name.clone(),
                        method,
                        trial,
                        layout,
                        success: rig.session.success(),
                        switches: rig.session.switches(),
                        seconds: rig.now().as_secs_f64(),
                    });
                    progress(outcomes.len(), total);
                }
            }
        }
    }
    let cpu = cpu.elapsed();
    let json = serde_json::to_vec_pretty(&outcomes).unwrap_or_default();
    std::fs::write(opts.out.join("bench.json"), json).map_err(|source| BenchError::Log {
        path: opts.out.clone(),
        source,
    })?;
    let report = crate::report::report(&logs, &opts.out, &ReportOptions::default())?;
    Ok(BenchSummary {
        outcomes,
        report,
        cpu,
        latencies: sim.latencies(),
    })
}

/// Runs one trial to its end: the arm reports, the participant knows its first need (for an
/// oracle), the trial starts, and the participant acts each control period until the plan is
/// done or `limit` of virtual time has passed; `wanted` always holds what it needs now.
pub fn drive(
    rig: &mut Lockstep,
    sim: &mut Participant,
    wanted: &Mutex<Option<Action>>,
    limit: Duration,
) {
    let src = InputSource::Script;
    let tell = |sim: &Participant| *wanted.lock().unwrap_or_else(|e| e.into_inner()) = sim.wanted();
    rig.step(None);
    sim.decide(rig.now(), &rig.session);
    tell(sim);
    rig.send(Event::Start);
    while rig.now() < limit {
        let act = sim.decide(rig.now(), &rig.session);
        tell(sim);
        match act {
            Act::Done => break,
            Act::Stick(st) => rig.step(Some((src, st))),
            Act::DPad(d) => {
                rig.send(Event::DPad(d));
                rig.step(Some((src, Stick::NEUTRAL)));
            }
            Act::CycleGroup => {
                rig.send(Event::CycleGroup);
                rig.step(Some((src, Stick::NEUTRAL)));
            }
        }
    }
    rig.hold(src, Stick::NEUTRAL, Duration::from_millis(200));
}

fn write_log(
    dir: &Path,
    header: &LogHeader,
    settings: &LogSettings,
    done: &SimulatedTrial,
) -> Result<(), BenchError> {
    let err = |source| BenchError::Log {
        path: dir.to_path_buf(),
        source,
    };
    let (folders, stem) = header.filing();
    let mut log =
        SessionLog::create(dir, folders, &stem, |t| header.start(t, settings)).map_err(err)?;
    done.write(&mut log).map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latencies_are_summarised_by_their_median_90th_percentile_and_slowest() {
        let ms = |v: &[u64]| {
            v.iter()
                .map(|m| Duration::from_millis(*m))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            Latencies::describe(&ms(&[900, 100, 500, 300, 700]), "predictions"),
            "5 predictions: median 0.50 s, 90th percentile 0.90 s, slowest 0.90 s"
        );
        assert_eq!(
            Latencies::describe(&ms(&[1200]), "rule writes"),
            "1 rule writes: median 1.20 s, 90th percentile 1.20 s, slowest 1.20 s"
        );
        assert_eq!(Latencies::describe(&[], "rule writes"), "no rule writes");
    }
}
