//! What the session and its consoles say to each other, and how it is framed: each message is
//! a 4-byte big-endian length and that many bytes of JSON, with a maximum size each way. The
//! session speaks first ([`ToConsole::Welcome`], naming the protocol), the console answers
//! ([`ToSession::Hello`]); then screens go out and commands come in.

use crate::core::learning::Example;
use crate::session::view::View;
use crate::session::{Command, Event};
use crate::tui::app::SessionFacts;
use crate::tui::study_screen::StudyScreen;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// The protocol's version: a console and a session of different versions do not talk.
pub const PROTOCOL: u32 = 1;

/// The largest message a console may send (a rule edit carries every rule).
pub const MAX_TO_SESSION: usize = 256 * 1024;

/// The largest message the session sends (a screen carries the rules and the examples).
pub const MAX_TO_CONSOLE: usize = 16 * 1024 * 1024;

/// What a read sets aside for a message before its bytes arrive.
const READ_AHEAD: usize = 64 * 1024;

/// From the session to a console.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", content = "body", rename_all = "kebab-case")]
pub enum ToConsole {
    /// The first message: which protocol the session speaks, and which lams it is.
    Welcome { protocol: u32, lams: String },
    /// What the console shows now (the latest; a console that fell behind missed the ones
    /// before it).
    Screen(Screen),
    /// The last message: why the session closes this console.
    Bye { reason: String },
}

/// From a console to the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", content = "body", rename_all = "kebab-case")]
pub enum ToSession {
    /// The first message: which protocol the console speaks.
    Hello {
        protocol: u32,
    },
    Command(ConsoleCommand),
}

/// What the session shows the consoles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "screen", content = "body", rename_all = "kebab-case")]
pub enum Screen {
    /// A trial runs: the session as the screen and the keys need it.
    Trial(Box<Snapshot>),
    /// Between the trials of a study: the study screen.
    Study(Box<StudyScreen>),
    /// Nothing to drive: the text says what the session is doing.
    Waiting(String),
}

/// The session at one moment, as a console's app reads it ([`SessionFacts`]): the full view
/// (never the blind one) and what the keys depend on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    pub view: View,
    pub started: bool,
    pub holding: bool,
    pub editable_rules: Option<Vec<String>>,
    pub examples: Vec<Example>,
    /// The participant's screen shows the blind view.
    pub participant_blind: bool,
}

impl Snapshot {
    /// The snapshot of `facts` (the session as the participant's screen reads it).
    pub fn of(facts: &impl SessionFacts, participant_blind: bool) -> Snapshot {
        Snapshot {
            view: facts.view(),
            started: facts.started(),
            holding: facts.holding(),
            editable_rules: facts.editable_rules(),
            examples: facts.examples(),
            participant_blind,
        }
    }
}

impl SessionFacts for Snapshot {
    fn view(&self) -> View {
        self.view.clone()
    }
    fn started(&self) -> bool {
        self.started
    }
    fn holding(&self) -> bool {
        self.holding
    }
    fn editable_rules(&self) -> Option<Vec<String>> {
        self.editable_rules.clone()
    }
    fn examples(&self) -> Vec<Example> {
        self.examples.clone()
    }
}

/// What a console may ask of the session: the experimenter's controls and the stops. Never the
/// stick, the D-pad or X: those are the participant's input devices.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "command", content = "body", rename_all = "kebab-case")]
pub enum ConsoleCommand {
    EStop,
    ReleaseStop,
    StartTrial,
    EndTrial,
    MarkGrasp,
    MarkRelease,
    ResetLayout,
    /// The rules as edited in the console's rule editor.
    SetRules(Vec<String>),
    /// Something for the experimenter's status line (e.g. "This method has no rules to edit").
    Notice(String),
    /// Turn the participant's blind view on or off.
    ToggleBlind,
    /// A choice on the study screen.
    Study(StudyStep),
}

/// The study screen's choices a console may make (pausing the study and bringing the arm
/// home are for the terminal at the arm).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "step", content = "reason", rename_all = "kebab-case")]
pub enum StudyStep {
    Start,
    RepeatLast,
    Skip(String),
    /// Start although a pre-flight check failed (confirmed on the console).
    Override,
    /// Undo the last repeat or skip, before the next trial starts.
    Undo,
}

impl ConsoleCommand {
    /// The command a console sends for a session event its app produced, if a console may
    /// send it: the stick, the D-pad, X and quit are not sent.
    pub fn from_event(event: &Event) -> Option<ConsoleCommand> {
        Some(match event {
            Event::EStop(_) => ConsoleCommand::EStop,
            Event::ReleaseStop(_) => ConsoleCommand::ReleaseStop,
            Event::Start => ConsoleCommand::StartTrial,
            Event::Notice(text) => ConsoleCommand::Notice(text.clone()),
            Event::Experimenter(c) => match c {
                Command::EndTrial => ConsoleCommand::EndTrial,
                Command::MarkGrasp => ConsoleCommand::MarkGrasp,
                Command::MarkRelease => ConsoleCommand::MarkRelease,
                Command::ResetLayout => ConsoleCommand::ResetLayout,
                Command::SetRules(rules) => ConsoleCommand::SetRules(rules.clone()),
            },
            _ => return None,
        })
    }
}

/// Why a message could not be sent or read.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    #[error("the connection closed in the middle of a message")]
    Truncated,
    #[error("a message of {len} bytes is over the limit of {max}")]
    TooLarge { len: usize, max: usize },
    #[error("not a lams message: {0}")]
    Malformed(#[from] serde_json::Error),
    #[error("this lams speaks protocol {ours}, the other side {theirs}: use the same lams on both")]
    Protocol { ours: u32, theirs: u32 },
    #[error("the other side did not start with a greeting")]
    NoGreeting,
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// `message` framed: its length, then its JSON.
pub fn encode<T: Serialize>(message: &T, max: usize) -> Result<Vec<u8>, WireError> {
    let json = serde_json::to_vec(message)?;
    let len = u32::try_from(json.len())
        .ok()
        .filter(|l| *l as usize <= max)
        .ok_or(WireError::TooLarge {
            len: json.len(),
            max,
        })?;
    let mut framed = Vec::with_capacity(4 + json.len());
    framed.extend_from_slice(&len.to_be_bytes());
    framed.extend_from_slice(&json);
    Ok(framed)
}

/// Writes `message`, framed.
pub async fn write<T: Serialize>(
    w: &mut (impl AsyncWrite + Unpin),
    message: &T,
    max: usize,
) -> Result<(), WireError> {
    w.write_all(&encode(message, max)?).await?;
    Ok(())
}

/// Reads one message of at most `max` bytes; `None` when the other side closed between
/// messages. Over the limit, nothing more is read.
pub async fn read<T: DeserializeOwned>(
    r: &mut (impl AsyncRead + Unpin),
    max: usize,
) -> Result<Option<T>, WireError> {
    let mut head = [0u8; 4];
    let mut got = 0;
    while got < head.len() {
        match r.read(&mut head[got..]).await? {
            0 if got == 0 => return Ok(None),
            0 => return Err(WireError::Truncated),
            n => got += n,
        }
    }
    let len = u32::from_be_bytes(head) as usize;
    if len > max {
        return Err(WireError::TooLarge { len, max });
    }
    // The buffer grows as the bytes arrive: a length that claims the whole limit and a
    // connection that sends four bytes cost four bytes.
    let mut body = Vec::with_capacity(len.min(READ_AHEAD));
    (&mut *r).take(len as u64).read_to_end(&mut body).await?;
    if body.len() < len {
        return Err(WireError::Truncated);
    }
    Ok(Some(serde_json::from_slice(&body)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_message_reads_back_as_written_and_a_bad_one_says_what_was_wrong() {
        let command = ToSession::Command(ConsoleCommand::SetRules(vec!["Pitch up first.".into()]));
        let framed = encode(&command, MAX_TO_SESSION).unwrap();
        let back: Option<ToSession> = read(&mut &framed[..], MAX_TO_SESSION).await.unwrap();
        assert_eq!(back, Some(command));
        // Closed between messages: no message, no error.
        let none: Option<ToSession> = read(&mut &[][..], MAX_TO_SESSION).await.unwrap();
        assert_eq!(none, None);
        // Cut short, too large, or not JSON of a message.
        let cut = read::<ToSession>(&mut &framed[..framed.len() - 1], MAX_TO_SESSION).await;
        assert!(matches!(cut, Err(WireError::Truncated)), "{cut:?}");
        let huge = (MAX_TO_SESSION as u32 + 1).to_be_bytes();
        let big = read::<ToSession>(&mut &huge[..], MAX_TO_SESSION).await;
        assert!(matches!(big, Err(WireError::TooLarge { .. })), "{big:?}");
        let junk = encode(&"stick", MAX_TO_SESSION).unwrap();
        let bad = read::<ToSession>(&mut &junk[..], MAX_TO_SESSION).await;
        assert!(matches!(bad, Err(WireError::Malformed(_))), "{bad:?}");
        assert!(matches!(
            encode(&"x".repeat(100), 10),
            Err(WireError::TooLarge { max: 10, .. })
        ));
    }

    #[test]
    fn a_console_sends_no_stick_no_d_pad_and_no_quit() {
        use crate::core::{Direction, Stick};
        use crate::session::InputSource;
        for event in [
            Event::Stick(InputSource::Keyboard, Stick::new(0.0, 1.0)),
            Event::DPad(Direction::Up),
            Event::CycleGroup,
            Event::Quit,
        ] {
            assert_eq!(ConsoleCommand::from_event(&event), None, "{event:?}");
        }
        assert_eq!(
            ConsoleCommand::from_event(&Event::EStop(crate::session::StopOrigin::Terminal)),
            Some(ConsoleCommand::EStop)
        );
    }
}
