//! The gamepad thread: one std thread owns gilrs (it is `Send`, not `Sync`), maps an Xbox-layout
//! controller to lams' inputs, and forwards them over a channel. Hot-plugging comes from
//! gilrs' connect and disconnect events.

use crate::core::{Direction, Stick};
use gilrs::{Axis, Button, EventType, GamepadId, Gilrs};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedSender;

/// How often the held stick is reported, so the session always has a fresh reading.
pub const REPORT_PERIOD: Duration = Duration::from_millis(20);

#[derive(Debug, Clone, PartialEq)]
pub enum PadEvent {
    Connected(String),
    Disconnected(String),
    Stick(Stick),
    DPad(Direction),
    CycleGroup,
    EStop,
    ReleaseStop,
    /// The dead-man button (LB) was pressed (true) or let go (false).
    Deadman(bool),
    /// gilrs could not start (no udev access, say): keyboard only.
    Unavailable(String),
}

/// The Xbox layout: D-pad, X (gilrs' West) cycles modes, B (East) stops, Start releases.
pub fn map_button(button: Button) -> Option<PadEvent> {
    Some(match button {
        Button::DPadUp => PadEvent::DPad(Direction::Up),
        Button::DPadDown => PadEvent::DPad(Direction::Down),
        Button::DPadLeft => PadEvent::DPad(Direction::Left),
        Button::DPadRight => PadEvent::DPad(Direction::Right),
        Button::West => PadEvent::CycleGroup,
        Button::East => PadEvent::EStop,
        Button::Start => PadEvent::ReleaseStop,
        _ => return None,
    })
}

/// Starts the thread. It ends when the receiver is dropped.
pub fn spawn(tx: UnboundedSender<PadEvent>) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("lams-gamepad".into())
        .spawn(move || run(tx))
}

fn run(tx: UnboundedSender<PadEvent>) {
    let mut gilrs = match Gilrs::new() {
        Ok(g) => g,
        Err(gilrs::Error::NotImplemented(g)) => g,
        Err(e) => {
            let _ = tx.send(PadEvent::Unavailable(e.to_string()));
            return;
        }
    };
    // The pad that drives: the first connected, or the last one that was touched.
    let mut active: Option<GamepadId> = None;
    for (id, pad) in gilrs.gamepads() {
        if tx
            .send(PadEvent::Connected(pad.name().to_string()))
            .is_err()
        {
            return;
        }
        active.get_or_insert(id);
    }
    let mut last_report = Instant::now();
    loop {
        while let Some(ev) = gilrs.next_event_blocking(Some(REPORT_PERIOD)) {
            let name = gilrs.gamepad(ev.id).name().to_string();
            let out = match ev.event {
                EventType::Connected => {
                    active.get_or_insert(ev.id);
                    Some(PadEvent::Connected(name))
                }
                EventType::Disconnected => {
                    if active == Some(ev.id) {
                        active = gilrs.gamepads().map(|(id, _)| id).find(|id| *id != ev.id);
                    }
                    Some(PadEvent::Disconnected(name))
                }
                EventType::ButtonPressed(Button::LeftTrigger, _) => Some(PadEvent::Deadman(true)),
                EventType::ButtonReleased(Button::LeftTrigger, _) => Some(PadEvent::Deadman(false)),
                EventType::ButtonPressed(button, _) => {
                    active = Some(ev.id);
                    map_button(button)
                }
                _ => None,
            };
            if let Some(out) = out
                && tx.send(out).is_err()
            {
                return;
            }
            if last_report.elapsed() >= REPORT_PERIOD {
                break;
            }
        }
        if let Some(pad) = active.and_then(|id| gilrs.connected_gamepad(id)) {
            let stick = Stick::new(
                pad.value(Axis::LeftStickX) as f64,
                pad.value(Axis::LeftStickY) as f64,
            );
            if tx.send(PadEvent::Stick(stick)).is_err() {
                return;
            }
        } else if tx.is_closed() {
            return;
        }
        last_report = Instant::now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xbox_buttons_map_to_lams_inputs() {
        assert_eq!(
            map_button(Button::DPadUp),
            Some(PadEvent::DPad(Direction::Up))
        );
        assert_eq!(
            map_button(Button::DPadLeft),
            Some(PadEvent::DPad(Direction::Left))
        );
        assert_eq!(map_button(Button::West), Some(PadEvent::CycleGroup));
        assert_eq!(map_button(Button::East), Some(PadEvent::EStop));
        assert_eq!(map_button(Button::Start), Some(PadEvent::ReleaseStop));
        assert_eq!(map_button(Button::South), None);
    }
}
