//! How a session's effects are carried out, written once for every executor: the live engine
//! (tokio, real time, `runtime::engine`) and lockstep (virtual time, `sim::lockstep`) each
//! implement [`Ports`] — the arm, the LLM, the saver, the session log, the screen — and hand
//! the session's effects to [`perform`], so both perform them in the same order with the same
//! consequences. A port that fails tells the session (a refused or lost arm command, a log that
//! can no longer be written), and what the session does about it is performed in turn.

use super::Session;
use super::event::{Effect, Event, Lane, RequestId};
use super::record::{LogRecord, RequestKind};
use crate::arm::{ArmCommand, ArmError};
use crate::core::learning::Learning;
use crate::core::prompt::Prompt;

/// What an executor offers the session's effects.
pub trait Ports {
    /// Sends `command` to the arm.
    fn arm(&mut self, command: ArmCommand) -> Result<(), ArmError>;
    /// Sends an LLM request; its answer comes back later as [`Event::Answered`], never before
    /// this returns.
    fn ask(&mut self, lane: Lane, id: RequestId, kind: RequestKind, prompt: Prompt);
    /// The answer to this request is no longer wanted (it may still come: the session drops it).
    fn cancel(&mut self, lane: Lane, id: RequestId);
    /// Tells the arm's safety layer whether the dead-man button is held.
    fn deadman(&mut self, held: bool);
    /// Has the server cache a prompt ([`Effect::Warm`]).
    fn warm(&mut self, prompt: Prompt);
    /// Saves `owner`'s learning in its own file.
    fn save(&mut self, owner: Lane, learning: Learning);
    /// Appends a record to the session log. An error is why the log can no longer be written:
    /// the session is told, and the log is not tried again.
    fn record(&mut self, record: LogRecord) -> Result<(), String>;
    /// Keeps the live method's prompt beside its request record (`at_ms` on the session's
    /// clock); an error as for [`record`](Ports::record).
    fn prompt(&mut self, at_ms: u64, id: RequestId, prompt: &Prompt) -> Result<(), String>;
    /// Something on screen changed.
    fn redraw(&mut self);
    /// The session is over: the executor stops.
    fn quit(&mut self);
}

/// Feeds `event` to `session` and performs what it asks for.
pub fn feed(session: &mut Session, ports: &mut impl Ports, event: Event) {
    let effects = session.handle(event);
    perform(session, ports, effects);
}

/// Performs `effects` in order. A failed arm command and a session log that cannot be written
/// go back to the session, and the effects of that (the zero twist and Stop after a refusal)
/// are performed in turn. The arm's failures among those are not reported again, so a refusing
/// arm cannot loop; a log's failure is always told (the log is not tried again after it).
pub fn perform(session: &mut Session, ports: &mut impl Ports, effects: Vec<Effect>) {
    perform_reporting(session, ports, effects, true);
}

fn perform_reporting(
    session: &mut Session,
    ports: &mut impl Ports,
    effects: Vec<Effect>,
    report_failures: bool,
) {
    for effect in effects {
        let failure = match effect {
            Effect::Arm(command) => match ports.arm(command) {
                Err(e) if report_failures => {
                    tracing::warn!("arm command {command:?} failed: {e}");
                    Some(Event::from(e))
                }
                Err(e) => {
                    tracing::warn!("arm command {command:?} failed: {e}");
                    None
                }
                Ok(()) => None,
            },
            Effect::Log(record) => ports.record(record).err().map(Event::Notice),
            Effect::Ask {
                lane,
                id,
                kind,
                prompt,
            } => {
                let kept = match lane {
                    Lane::Live => {
                        let at_ms = session.now().as_millis() as u64;
                        ports.prompt(at_ms, id, &prompt).err().map(Event::Notice)
                    }
                    Lane::Shadow(_) => None,
                };
                ports.ask(lane, id, kind, prompt);
                kept
            }
            Effect::Cancel { lane, id } => {
                ports.cancel(lane, id);
                None
            }
            Effect::Deadman(held) => {
                ports.deadman(held);
                None
            }
            Effect::Warm(prompt) => {
                ports.warm(prompt);
                None
            }
            Effect::Save { owner, learning } => {
                ports.save(owner, learning);
                None
            }
            Effect::Redraw => {
                ports.redraw();
                None
            }
            Effect::Quit => {
                ports.quit();
                None
            }
        };
        if let Some(event) = failure {
            let follow = session.handle(event);
            perform_reporting(session, ports, follow, false);
        }
    }
}
