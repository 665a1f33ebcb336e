//! The part of the runtime that needs no terminal: the session, the arm, the LLM calls in
//! flight and the saver, with the effects performed. The terminal loop drives it; tests drive
//! it headless with real time and a real (mock) LLM server. Shadow methods (`--shadow`) have
//! calls and savers of their own: their calls are sent after the live method's and run beside
//! them, at most one mode and one rule request per method at a time.

use crate::arm::{ArmBackend, StopOnDrop};
use crate::core::learning::Learning;
use crate::core::prompt::Prompt;
use crate::core::selection::Prediction;
use crate::core::task::{Task, TaskError};
use crate::core::{Speeds, StickResponse};
use crate::llm::predict::{predict, warm, write_rules};
use crate::llm::{LlmClient, NoLlm};
use crate::session::LogRecord;
use crate::session::methods::{Method, MethodError, MethodSetup};
use crate::session::{Control, Effect, Event, LlmFailure, RequestId, Session, Setup};
use crate::store::learning;
use crate::store::session_log::SessionLog;
use std::collections::HashMap;
use std::path::PathBuf;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender};

/// Everything a `Engine` is made from.
pub struct EngineOptions {
    pub task: Task,
    pub layout: usize,
    pub trial: Option<u32>,
    pub method: Method,
    pub method_setup: MethodSetup,
    pub control: Control,
    pub stick: StickResponse,
    pub speeds: Speeds,
    pub arm: Box<dyn ArmBackend>,
    /// The LLM, or why there is none (LLM methods then keep their mode and say so).
    pub llm: Result<LlmClient, NoLlm>,
    /// Where the method's learning is saved (per participant and task).
    pub learning_path: Option<PathBuf>,
    /// The trial's session log, if one is kept.
    pub session_log: Option<SessionLog>,
    /// Methods run beside the live one, as the paper's shadow mode did (none: no shadows).
    pub shadows: Vec<ShadowOptions>,
}

/// A shadow method: what it has learned before, and where its learning is saved (its own file,
/// never the live method's).
pub struct ShadowOptions {
    pub method: Method,
    pub learning: Learning,
    pub learning_path: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Method(#[from] MethodError),
    #[error(transparent)]
    Task(#[from] TaskError),
}

/// Whose LLM calls a link makes: the live method's, or the shadow methods' (ids of their own).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Lane {
    Live,
    Shadow,
}

impl Lane {
    /// The event answering a mode request on this lane.
    fn predicted(self, id: RequestId, result: Result<Prediction, LlmFailure>) -> Event {
        match self {
            Lane::Live => Event::Predicted { id, result },
            Lane::Shadow => Event::ShadowPredicted { id, result },
        }
    }

    /// The event answering a rule request on this lane.
    fn rules_written(self, id: RequestId, result: Result<String, LlmFailure>) -> Event {
        match self {
            Lane::Live => Event::RulesWritten { id, result },
            Lane::Shadow => Event::ShadowRulesWritten { id, result },
        }
    }
}

/// The LLM calls in flight: each runs as its own task and answers through the channel, so the
/// control loop never waits on one.
pub(crate) struct LlmLink {
    client: std::result::Result<LlmClient, NoLlm>,
    calls: HashMap<RequestId, tokio::task::AbortHandle>,
    /// The cache-warming call in flight: a newer prefix replaces it.
    warming: Option<tokio::task::AbortHandle>,
    answers: UnboundedSender<Event>,
    lane: Lane,
}

impl LlmLink {
    fn new(
        client: std::result::Result<LlmClient, NoLlm>,
        answers: UnboundedSender<Event>,
        lane: Lane,
    ) -> LlmLink {
        LlmLink {
            client,
            calls: HashMap::new(),
            warming: None,
            answers,
            lane,
        }
    }

    fn start(
        &mut self,
        id: RequestId,
        call: impl std::future::Future<Output = Event> + Send + 'static,
    ) {
        let answers = self.answers.clone();
        let shadow = self.lane == Lane::Shadow;
        let handle = tokio::spawn(async move {
            if shadow {
                // The live request of the same moment was spawned first: let it go first.
                tokio::task::yield_now().await;
            }
            let _ = answers.send(call.await);
        });
        self.calls.retain(|_, h| !h.is_finished());
        self.calls.insert(id, handle.abort_handle());
    }

    fn predict(&mut self, id: RequestId, prompt: Prompt) {
        let lane = self.lane;
        match self.client.clone() {
            Ok(client) => self.start(id, async move {
                let result = predict(&client, &prompt).await.map_err(LlmFailure::from);
                lane.predicted(id, result)
            }),
            Err(why) => {
                let result = Err(LlmFailure::no_llm(why.to_string()));
                let _ = self.answers.send(lane.predicted(id, result));
            }
        }
    }

    fn write_rules(&mut self, id: RequestId, prompt: Prompt) {
        let lane = self.lane;
        match self.client.clone() {
            Ok(client) => self.start(id, async move {
                let result = write_rules(&client, &prompt)
                    .await
                    .map_err(LlmFailure::from);
                lane.rules_written(id, result)
            }),
            Err(why) => {
                let result = Err(LlmFailure::no_llm(why.to_string()));
                let _ = self.answers.send(lane.rules_written(id, result));
            }
        }
    }

    /// Sends the prompt prefix for the server to cache, if the client is set to; nothing
    /// waits for the answer. Only the newest prefix is worth the server's time, so it
    /// replaces a warming call still out.
    fn warm(&mut self, prefix: Prompt) {
        let Ok(client) = &self.client else { return };
        if !client.config().warm_cache {
            return;
        }
        if let Some(old) = self.warming.take() {
            old.abort();
        }
        let client = client.clone();
        let handle = tokio::spawn(async move {
            match warm(&client, &prefix).await {
                Ok(Some(c)) => {
                    let usage = c.usage.unwrap_or_default();
                    tracing::debug!(
                        "prompt cache warmed: {} prompt tokens ({} from the cache) in {} ms",
                        usage.prompt_tokens,
                        usage.cached_tokens.unwrap_or(0),
                        c.latency.as_millis()
                    );
                }
                Ok(None) => {}
                // The prediction that follows meets the same server and says what is wrong.
                Err(e) => tracing::debug!("warming the prompt cache failed: {e}"),
            }
        });
        self.warming = Some(handle.abort_handle());
    }

    fn cancel(&mut self, id: RequestId) {
        if let Some(h) = self.calls.remove(&id) {
            h.abort();
        }
    }
}

/// Saves learning files on a thread of their own, in order, so a slow disk never stalls the
/// control loop.
fn spawn_saver(path: PathBuf, task: String) -> std::sync::mpsc::Sender<Learning> {
    let (tx, rx) = std::sync::mpsc::channel::<Learning>();
    let spawned = std::thread::Builder::new()
        .name("lams-save".into())
        .spawn(move || {
            while let Ok(mut learning) = rx.recv() {
                // Only the newest of a burst matters.
                while let Ok(newer) = rx.try_recv() {
                    learning = newer;
                }
                match learning::save(&path, &task, &learning) {
                    Ok(()) => tracing::info!(
                        "saved {} rules, {} examples to {}",
                        learning.rules.len(),
                        learning.examples.len(),
                        path.display()
                    ),
                    Err(e) => tracing::error!("{e}"),
                }
            }
        });
    if let Err(e) = spawned {
        tracing::error!("no saver thread, learning will not be saved: {e}");
    }
    tx
}

/// The session with its arm and its LLM link: feed it events, and it performs what the session
/// asks for. LLM answers arrive on the receiver `Engine::new` returns; feed them back in.
pub struct Engine {
    pub session: Session,
    pub arm: StopOnDrop,
    llm: LlmLink,
    saver: Option<std::sync::mpsc::Sender<Learning>>,
    /// The shadow methods' calls, and their savers (each its own file).
    shadow_llm: LlmLink,
    shadow_savers: HashMap<Method, std::sync::mpsc::Sender<Learning>>,
    session_log: Option<SessionLog>,
    /// Something visible changed since the last draw.
    pub dirty: bool,
    pub quit: bool,
}

impl Engine {
    pub fn new(o: EngineOptions) -> Result<(Engine, UnboundedReceiver<Event>), EngineError> {
        let setup = Setup {
            task: o.task,
            layout: o.layout,
            trial: o.trial,
            arm: o.arm.name().to_string(),
            control: o.control,
            stick: o.stick,
            speeds: o.speeds,
            predictor: match &o.llm {
                Ok(c) => describe(c),
                Err(why) => format!("offline: {why}"),
            },
        };
        let switcher = crate::session::methods::method(o.method, &o.method_setup)?;
        let task_name = setup.task.name.clone();
        let mut shadows = Vec::new();
        let mut shadow_savers = HashMap::new();
        for s in o.shadows {
            let setup = MethodSetup {
                learning: s.learning,
                ..o.method_setup.clone()
            };
            shadows.push(crate::session::methods::method(s.method, &setup)?);
            if let Some(path) = s.learning_path {
                shadow_savers.insert(s.method, spawn_saver(path, task_name.clone()));
            }
        }
        let session = Session::new(setup, switcher)?.with_shadows(shadows);
        let (answers, answers_rx) = tokio::sync::mpsc::unbounded_channel();
        let mut core = Engine {
            session,
            arm: StopOnDrop(o.arm),
            shadow_llm: LlmLink::new(o.llm.clone(), answers.clone(), Lane::Shadow),
            llm: LlmLink::new(o.llm, answers, Lane::Live),
            saver: o.learning_path.map(|p| spawn_saver(p, task_name)),
            shadow_savers,
            session_log: o.session_log,
            dirty: true,
            quit: false,
        };
        // The arm's first reading, at time 0, before anything else: a trial starts from the
        // pose it measures. An arm with nothing to report yet is left to the control loop's
        // polls (and Start waits for its first reading).
        if let Ok(state) = core.arm.poll(crate::core::Time::ZERO) {
            core.feed(Event::Arm(state));
        }
        Ok((core, answers_rx))
    }

    /// Writes to the session log; a failing log is reported once and then given up, never
    /// allowed to stop the arm's control.
    fn write_log(&mut self, write: impl FnOnce(&mut SessionLog) -> std::io::Result<()>) {
        if let Some(log) = self.session_log.as_mut()
            && let Err(e) = write(log)
        {
            let path = log.path().display().to_string();
            tracing::error!("session log {path}: {e}; no longer written");
            self.session_log = None;
            self.feed(Event::Notice(format!(
                "The session log {path} cannot be written: {e}"
            )));
        }
    }

    /// Polls the arm and passes its state (or its loss) to the session.
    pub fn poll_arm(&mut self, now: crate::core::Time) {
        match self.arm.poll(now) {
            Ok(state) => self.feed(Event::Arm(state)),
            Err(e) => self.feed(Event::from(e)),
        }
    }

    pub fn feed(&mut self, event: Event) {
        let effects = self.session.handle(event);
        self.perform(effects, true);
    }

    fn perform(&mut self, effects: Vec<Effect>, report_failures: bool) {
        for effect in effects {
            match effect {
                Effect::Arm(command) => {
                    if let Err(e) = self.arm.send(&command) {
                        tracing::warn!("arm command {command:?} failed: {e}");
                        if report_failures {
                            let follow = self.session.handle(Event::from(e));
                            self.perform(follow, false);
                        }
                    }
                }
                Effect::Log(record) => {
                    if !matches!(record, LogRecord::Stick { .. })
                        && let Ok(line) = serde_json::to_string(&record)
                    {
                        tracing::info!(target: "lams::record", "{line}");
                    }
                    self.write_log(|log| log.record(&record));
                }
                Effect::Predict { id, prompt } => {
                    let at = self.session.now().as_millis() as u64;
                    self.write_log(|log| log.prompt(at, &prompt));
                    self.llm.predict(id, prompt)
                }
                Effect::WriteRules { id, prompt } => {
                    let at = self.session.now().as_millis() as u64;
                    self.write_log(|log| log.prompt(at, &prompt));
                    self.llm.write_rules(id, prompt)
                }
                Effect::Cancel(id) => self.llm.cancel(id),
                Effect::Warm(prefix) => self.llm.warm(prefix),
                Effect::ShadowPredict { id, prompt } => self.shadow_llm.predict(id, prompt),
                Effect::ShadowWriteRules { id, prompt } => self.shadow_llm.write_rules(id, prompt),
                Effect::ShadowCancel(id) => self.shadow_llm.cancel(id),
                Effect::SaveLearning(learning) => save(self.saver.as_ref(), learning),
                Effect::SaveShadowLearning { method, learning } => {
                    save(self.shadow_savers.get(&method), learning)
                }
                Effect::Redraw => self.dirty = true,
                Effect::Quit => self.quit = true,
            }
        }
    }
}

/// Hands `learning` to its saver thread, if it has one.
fn save(saver: Option<&std::sync::mpsc::Sender<Learning>>, learning: Learning) {
    match saver {
        Some(tx) => {
            if tx.send(learning).is_err() {
                tracing::error!("the saver thread is gone; learning not saved");
            }
        }
        None => tracing::info!("learning not saved: no data folder"),
    }
}

/// "gpt-4o at 127.0.0.1:8080/v1", for the status line (never the key).
pub fn describe(client: &LlmClient) -> String {
    let c = client.config();
    let url = c
        .base_url
        .trim_start_matches("https://")
        .trim_start_matches("http://");
    format!("{} at {}", c.model, url)
}
