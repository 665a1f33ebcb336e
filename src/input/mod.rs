//! The input seam: every device a person drives with is a source of events — connected, lost,
//! a stick, a one-axis reading, switches, commands (the D-pad, the next mode, the e-stop, its
//! release, the dead-man) and the screens' commands (confirm, back, choose, help) — merged
//! into one stream the runtime reads ([`spawn`]). The sources: gilrs for Xbox-layout pads
//! ([`gilrs`], feature `gamepad`) and evdev for everything else a mapping names ([`evdev`],
//! feature `evdev`); what a device's codes mean is its mapping's ([`mapping`], as data), turned
//! into events by the pure [`mapper`]. The terminal's keyboard is the runtime's own source.
//! For unattended runs, [`sim`] is a scripted source: the simulated participant, live.

pub mod codes;
pub mod device;
#[cfg(feature = "evdev")]
pub mod evdev;
#[cfg(feature = "gamepad")]
pub mod gilrs;
pub mod mapper;
pub mod mapping;
pub mod raw;
pub mod sim;

use crate::core::{Direction, Stick};
use crate::session::{Event, InputSource, StopOrigin, Switch};
use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyEventState, KeyModifiers};
pub use mapping::{Choice, Mapping, Ui};
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender};

/// Says whether another source drives gilrs' pad of this name, vendor and product (the
/// evdev source, whose mapping takes it: the Xbox Adaptive Controller, a joystick).
pub type Claimed = std::sync::Arc<dyn Fn(&str, Option<u16>, Option<u16>) -> bool + Send + Sync>;

/// How often a connected source reports its stick: the session's watchdog counts on it.
pub const REPORT_PERIOD: Duration = Duration::from_millis(20);

/// A command of a device (pressed; the dead-man pressed and let go).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    DPad(Direction),
    CycleGroup,
    EStop,
    ReleaseStop,
    Deadman(bool),
}

/// One event of the merged stream.
#[derive(Debug, Clone, PartialEq)]
pub enum InputEvent {
    Connected(InputSource, String),
    Lost(InputSource, String),
    Stick(InputSource, Stick),
    Axis(InputSource, f64),
    Switch(InputSource, Switch, bool),
    Command(InputSource, Command),
    /// A command for the screens, as the key it stands for ([`ui_key`]).
    Ui(InputSource, Ui),
    /// Something the person at the robot PC should be told once: a device that cannot be
    /// opened and how to fix it.
    Notice(String),
    /// A source cannot run at all (gilrs without udev, say): for the log.
    Unavailable(String),
}

/// Where an e-stop from `source` came from.
pub fn origin(source: InputSource) -> StopOrigin {
    match source {
        InputSource::Gamepad => StopOrigin::Gamepad,
        InputSource::Keyboard | InputSource::Script => StopOrigin::Terminal,
        InputSource::Device(_) => StopOrigin::Device,
    }
}

impl InputEvent {
    /// The session's event for it; `None` for the screens' commands (they go to the screens
    /// as keys) and the notices.
    pub fn session_event(&self) -> Option<Event> {
        Some(match self.clone() {
            InputEvent::Connected(s, name) => Event::InputConnected(s, name),
            InputEvent::Lost(s, name) => Event::InputLost(s, name),
            InputEvent::Stick(s, st) => Event::Stick(s, st),
            InputEvent::Axis(s, v) => Event::Axis(s, v),
            InputEvent::Switch(source, switch, pressed) => Event::Switch {
                source,
                switch,
                pressed,
            },
            InputEvent::Command(s, c) => match c {
                Command::DPad(d) => Event::DPad(d),
                Command::CycleGroup => Event::CycleGroup,
                Command::EStop => Event::EStop(origin(s)),
                Command::ReleaseStop => Event::ReleaseStop(origin(s)),
                Command::Deadman(held) => Event::Deadman(s, held),
            },
            InputEvent::Ui(..) | InputEvent::Notice(_) | InputEvent::Unavailable(_) => {
                return None;
            }
        })
    }
}

/// The key a screen command stands for: confirm is Enter, back Esc, choose the arrows, help
/// `?`. The arrows drive the keyboard's stick on the teleoperation screen, so the runtime
/// passes them only where they choose (see [`ui_key_for_app`]).
pub fn ui_key(ui: Ui) -> KeyEvent {
    let code = match ui {
        Ui::Confirm => KeyCode::Enter,
        Ui::Back => KeyCode::Esc,
        Ui::Up => KeyCode::Up,
        Ui::Down => KeyCode::Down,
        Ui::Left => KeyCode::Left,
        Ui::Right => KeyCode::Right,
        Ui::Help => KeyCode::Char('?'),
    };
    KeyEvent {
        code,
        modifiers: KeyModifiers::NONE,
        kind: KeyEventKind::Press,
        state: KeyEventState::NONE,
    }
}

/// The key for the participant's app, if it may have it: confirm, back and help always; the
/// choosing arrows only while the help is open (elsewhere they would push the stick).
pub fn ui_key_for_app(ui: Ui, help_open: bool) -> Option<KeyEvent> {
    let choose = matches!(ui, Ui::Up | Ui::Down | Ui::Left | Ui::Right);
    (!choose || help_open).then(|| ui_key(ui))
}

/// What the input sources are asked to open.
#[derive(Debug, Clone, Default)]
pub struct InputOptions {
    /// Every mapping known (built-in and the user's).
    pub mappings: Vec<Mapping>,
    /// The mapping and device chosen (`--input`, `--input-device`, `[input]`).
    pub choice: Choice,
    /// The scripted participant (`--input sim`) instead of every device.
    pub scripted: Option<sim::Scripted>,
}

impl InputOptions {
    /// The mappings of `config_dir` (built-in and the user's; a user file with an error is
    /// logged and left out) and the choice.
    pub fn load(config_dir: Option<&std::path::Path>, choice: Choice) -> InputOptions {
        let (mappings, errors) = Mapping::all(config_dir);
        for e in errors {
            tracing::warn!("input mapping left out: {e}");
        }
        InputOptions {
            mappings,
            choice,
            scripted: None,
        }
    }
}

/// Starts every input source lams has (gilrs for the Xbox-layout pads, evdev for the
/// devices a mapping takes) on one stream; a source that cannot start says so on it. The
/// sources end when the receiver is dropped.
pub fn spawn(opts: &InputOptions) -> UnboundedReceiver<InputEvent> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    start(opts, tx);
    rx
}

fn start(opts: &InputOptions, tx: UnboundedSender<InputEvent>) {
    // The scripted participant drives alone: no device of the machine joins in.
    if let Some(scripted) = &opts.scripted {
        sim::spawn(scripted.clone(), tx);
        return;
    }
    #[cfg(feature = "evdev")]
    #[cfg_attr(not(feature = "gamepad"), allow(unused_variables))]
    let claimed = evdev::spawn(opts, tx.clone());
    #[cfg(feature = "gamepad")]
    {
        #[cfg(not(feature = "evdev"))]
        let claimed: Claimed = std::sync::Arc::new(|_: &str, _, _| false);
        if let Err(e) = gilrs::spawn(tx.clone(), claimed) {
            tracing::warn!("no gamepad thread: {e}");
        }
    }
    let _ = (opts, tx);
}

/// An input device as `lams devices` lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct Seen {
    /// `gilrs` or `evdev`.
    pub source: &'static str,
    pub identity: mapping::Identity,
    /// The mapping it would get, or why none, or that gilrs drives it.
    pub verdict: mapping::Verdict,
}

/// Every input device lams can see now, with what each would get; and the problems met
/// (devices that cannot be opened, with the fix).
#[allow(clippy::vec_init_then_push)] // what is pushed depends on the features
pub fn devices(opts: &InputOptions) -> (Vec<Seen>, Vec<String>) {
    #[allow(unused_mut)]
    let mut seen = Vec::new();
    let mut problems = Vec::new();
    #[cfg(feature = "evdev")]
    {
        let (s, p) = evdev::list(opts);
        seen.extend(s);
        problems.extend(p);
    }
    #[cfg(not(feature = "evdev"))]
    problems
        .push("this lams was built without the evdev feature: only gilrs' pads are seen".into());
    #[cfg(feature = "gamepad")]
    {
        match ::gilrs::Gilrs::new() {
            Ok(g) | Err(::gilrs::Error::NotImplemented(g)) => {
                for (_, pad) in g.gamepads() {
                    let identity = mapping::Identity {
                        name: pad.os_name().to_owned(),
                        vendor: pad.vendor_id().unwrap_or(0),
                        product: pad.product_id().unwrap_or(0),
                        path: String::new(),
                        class: Some(mapping::Class::Gamepad),
                    };
                    // The evdev source lists the same pad with its path; say it once.
                    if seen.iter().any(|s: &Seen| {
                        s.identity.name == identity.name
                            && (s.identity.vendor, s.identity.product)
                                == (identity.vendor, identity.product)
                    }) {
                        continue;
                    }
                    seen.push(Seen {
                        source: "gilrs",
                        identity,
                        verdict: mapping::Verdict::Gilrs,
                    });
                }
            }
            Err(e) => problems.push(format!("gilrs cannot start: {e}")),
        }
    }
    let _ = opts;
    (seen, problems)
}

/// The fix for a device that cannot be opened for want of permission.
pub const PERMISSION_FIX: &str = "add yourself to the `input` group (sudo usermod -aG input $USER, \
     then log in again), or give the device to your user with a udev rule \
     (docs/inputs.md, \"Permissions\")";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_devices_stop_is_the_devices_and_the_gamepads_the_gamepads() {
        let ev = InputEvent::Command(InputSource::Device(2), Command::EStop);
        assert_eq!(ev.session_event(), Some(Event::EStop(StopOrigin::Device)));
        let ev = InputEvent::Command(InputSource::Gamepad, Command::ReleaseStop);
        assert_eq!(
            ev.session_event(),
            Some(Event::ReleaseStop(StopOrigin::Gamepad))
        );
        let ev = InputEvent::Switch(InputSource::Device(1), Switch::Select, true);
        assert_eq!(
            ev.session_event(),
            Some(Event::Switch {
                source: InputSource::Device(1),
                switch: Switch::Select,
                pressed: true
            })
        );
        assert_eq!(
            InputEvent::Ui(InputSource::Device(1), Ui::Confirm).session_event(),
            None
        );
    }

    #[test]
    fn the_choosing_arrows_reach_the_app_only_where_they_choose() {
        assert_eq!(ui_key_for_app(Ui::Up, false), None);
        assert_eq!(
            ui_key_for_app(Ui::Up, true).map(|k| k.code),
            Some(KeyCode::Up)
        );
        assert_eq!(
            ui_key_for_app(Ui::Confirm, false).map(|k| k.code),
            Some(KeyCode::Enter)
        );
        assert_eq!(
            ui_key_for_app(Ui::Help, false).map(|k| k.code),
            Some(KeyCode::Char('?'))
        );
        assert_eq!(ui_key(Ui::Back).code, KeyCode::Esc);
    }
}
