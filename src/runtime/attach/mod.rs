//! Two screens, one session. The process that owns the arm shows the participant's view on
//! its terminal; experimenter consoles (`lams attach`, often over SSH) connect over a Unix
//! socket only this user may reach ([`place`]), receive the session's screens and send
//! commands ([`wire`]). The server runs on a thread of its own ([`server`]); the session's
//! side of it during a trial is [`Screens`], which checks every command before it becomes a
//! session event. A console lost is nothing to the trial; the e-stop works from every screen.

pub mod console;
pub mod place;
pub mod server;
pub mod wire;

pub use place::{Place, PlaceError};
pub use server::{Arrival, Message, Server};
pub use wire::{ConsoleCommand, Screen, Snapshot, StudyStep};

use super::engine::Engine;
use crate::core::learning::Example;
use crate::session::view::View;
use crate::session::{Command, Event, Session, StopOrigin};
use crate::tui::app::{App, SessionFacts};
use crate::tui::rule_editor::MAX_RULE_CHARS;

/// The longest notice a console may put on the status line.
const MAX_NOTICE_CHARS: usize = 200;

/// The session as both screens show it: its view, with what only the runtime knows of the
/// trial (its log, the study's progress).
pub struct TrialFacts<'a> {
    pub session: &'a Session,
    pub log: Option<&'a str>,
    pub study: Option<&'a str>,
}

impl SessionFacts for TrialFacts<'_> {
    fn view(&self) -> View {
        View {
            log: self.log.map(str::to_owned),
            study: self.study.map(str::to_owned),
            ..self.session.view()
        }
    }
    fn started(&self) -> bool {
        self.session.started()
    }
    fn holding(&self) -> bool {
        SessionFacts::holding(self.session)
    }
    fn editable_rules(&self) -> Option<Vec<String>> {
        self.session.editable_rules()
    }
    fn examples(&self) -> Vec<Example> {
        self.session.examples()
    }
}

/// A trial's two screens as the session sees them: the participant's app (drawn on the
/// terminal at the arm, when there is one; its blind view a console may turn on or off), what
/// only the runtime knows of the trial, and the consoles' server, if consoles may attach.
pub struct Screens<'s> {
    pub participant: App,
    pub log: Option<String>,
    pub study: Option<String>,
    pub server: Option<&'s mut Server>,
}

impl<'s> Screens<'s> {
    /// What both screens show of `session`.
    pub fn facts<'a>(&'a self, session: &'a Session) -> TrialFacts<'a> {
        TrialFacts {
            session,
            log: self.log.as_deref(),
            study: self.study.as_deref(),
        }
    }

    /// The participant's app, and what it shows of `session`: for its keys and its frames.
    pub fn participant<'a>(&'a mut self, session: &'a Session) -> (&'a mut App, TrialFacts<'a>) {
        let facts = TrialFacts {
            session,
            log: self.log.as_deref(),
            study: self.study.as_deref(),
        };
        (&mut self.participant, facts)
    }

    /// Sends the consoles the session as it is now (never waits).
    pub fn publish(&self, session: &Session) {
        if let Some(server) = self.server.as_deref() {
            let snapshot = Snapshot::of(&self.facts(session), self.participant.blind());
            server.publish(Screen::Trial(Box::new(snapshot)));
        }
    }

    /// The next thing a console did; never resolves without a server.
    pub async fn next(&mut self) -> Message {
        match self.server.as_deref_mut() {
            Some(server) => server.recv().await,
            None => std::future::pending().await,
        }
    }

    /// What a console did, done: an attach or a leave told on the experimenter's status line
    /// (nothing else changes: a console lost is nothing to the trial), a command checked and
    /// fed to the session, or refused with a notice saying why.
    pub fn take(&mut self, engine: &mut Engine, message: Message) {
        let id = message.console;
        match message.arrival {
            Arrival::Attached { attached } => {
                engine.feed(Event::Notice(format!(
                    "Console {id} attached ({attached} attached)"
                )));
                engine.io.dirty = true;
            }
            Arrival::Left { reason, attached } => engine.feed(Event::Notice(format!(
                "Console {id} left: {reason} ({attached} attached)"
            ))),
            Arrival::Command(ConsoleCommand::ToggleBlind) => {
                let blind = !self.participant.blind();
                self.participant.set_blind(blind);
                engine.feed(Event::Notice(participant_blind_notice(blind).into()));
            }
            Arrival::Command(command) => match accept(command, &engine.session, id) {
                Ok(events) => {
                    for event in events {
                        engine.feed(event);
                    }
                }
                Err(why) => engine.feed(Event::Notice(format!("Console {id}: {why}"))),
            },
        }
    }
}

/// What the experimenter is told when a console turned the participant's blind view on or off.
pub fn participant_blind_notice(blind: bool) -> &'static str {
    if blind {
        "The participant's screen is blind to the method"
    } else {
        "The participant's screen shows the method"
    }
}

/// The session events console `console`'s command makes during a trial, or why it is refused:
/// each is checked against what the session is now, whatever the console believed it was. Its
/// stops carry the console's number: the session releases a console's release only of that
/// console's own stop.
pub fn accept(
    command: ConsoleCommand,
    session: &Session,
    console: u32,
) -> Result<Vec<Event>, String> {
    let experimenter = |c| Ok(vec![Event::Experimenter(c)]);
    let here = StopOrigin::Console(console);
    match command {
        ConsoleCommand::EStop => Ok(vec![Event::EStop(here)]),
        ConsoleCommand::ReleaseStop => Ok(vec![Event::ReleaseStop(here)]),
        ConsoleCommand::StartTrial if session.started() => {
            Err("the trial has started already".into())
        }
        ConsoleCommand::StartTrial => Ok(vec![Event::Start]),
        ConsoleCommand::EndTrial if !session.started() => Err("no trial has started".into()),
        ConsoleCommand::EndTrial if session.ended() => Err("the trial has ended".into()),
        ConsoleCommand::EndTrial => experimenter(Command::EndTrial),
        ConsoleCommand::MarkGrasp => experimenter(Command::MarkGrasp),
        ConsoleCommand::MarkRelease => experimenter(Command::MarkRelease),
        ConsoleCommand::ResetLayout => experimenter(Command::ResetLayout),
        ConsoleCommand::SetRules(_) if session.editable_rules().is_none() => Err(format!(
            "the {} method has no rules to edit",
            session.method()
        )),
        ConsoleCommand::SetRules(rules) => {
            if let Some(long) = rules.iter().find(|r| r.chars().count() > MAX_RULE_CHARS) {
                return Err(format!(
                    "a rule of {} characters is too long (at most {MAX_RULE_CHARS}); the rules \
                     stay as they were",
                    long.chars().count()
                ));
            }
            if rules.iter().any(|r| r.chars().any(char::is_control)) {
                return Err("a rule with a control character; the rules stay as they were".into());
            }
            experimenter(Command::SetRules(rules))
        }
        ConsoleCommand::Notice(text) => {
            let text: String = text
                .chars()
                .filter(|c| !c.is_control())
                .take(MAX_NOTICE_CHARS)
                .collect();
            Ok(vec![Event::Notice(text)])
        }
        ConsoleCommand::ToggleBlind => Ok(Vec::new()),
        ConsoleCommand::Study(_) => {
            Err("the study screen's choices wait for the trial's end".into())
        }
    }
}
