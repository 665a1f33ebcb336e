//! The keyboard as a stick for SSH use: the direction keys held (which key is which comes from
//! the keymap).
//!
//! Most terminals report presses and auto-repeats but no releases, so a direction counts as
//! held from a press until the repeat that should follow it fails to arrive. Terminals with
//! the kitty keyboard protocol also report releases, which end the hold at once.

use crate::core::{Direction, Stick, Time};
use crate::store::config::Keyboard;
use crossterm::event::KeyEventKind;
use std::time::Duration;

/// A stick made of held keys.
#[derive(Debug, Clone)]
pub struct KeyStick {
    first_hold: Duration,
    repeat_hold: Duration,
    deflection: f64,
    /// Per direction: held until this time, unless renewed.
    until: [Option<Time>; 4],
}

impl KeyStick {
    pub fn new(config: &Keyboard) -> KeyStick {
        KeyStick {
            first_hold: Duration::from_millis(config.first_hold_ms),
            repeat_hold: Duration::from_millis(config.repeat_hold_ms),
            deflection: config.deflection.clamp(0.0, 1.0),
            until: [None; 4],
        }
    }

    /// A key event for a stick direction at `now`.
    pub fn key(&mut self, d: Direction, kind: KeyEventKind, now: Time) {
        let slot = &mut self.until[d.index()];
        *slot = match kind {
            KeyEventKind::Release => None,
            // Without the kitty protocol a repeat arrives as another press: a press while the
            // key is still held is a repeat. A repeat never shortens a hold.
            KeyEventKind::Press | KeyEventKind::Repeat => match *slot {
                Some(t) if t > now => Some(t.max(now + self.repeat_hold)),
                _ if kind == KeyEventKind::Repeat => Some(now + self.repeat_hold),
                _ => Some(now + self.first_hold),
            },
        };
    }

    /// Lets go of every key (focus lost, help opened, e-stop).
    pub fn release_all(&mut self) {
        self.until = [None; 4];
    }

    pub fn stick(&mut self, now: Time) -> Stick {
        for u in self.until.iter_mut() {
            if u.is_some_and(|t| t <= now) {
                *u = None;
            }
        }
        let on = |d: Direction| {
            if self.until[d.index()].is_some() {
                self.deflection
            } else {
                0.0
            }
        };
        Stick::new(
            on(Direction::Right) - on(Direction::Left),
            on(Direction::Up) - on(Direction::Down),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Time {
        Duration::from_millis(v)
    }

    #[test]
    fn a_press_holds_until_repeats_stop() {
        let mut k = KeyStick::new(&Keyboard::default());
        k.key(Direction::Up, KeyEventKind::Press, ms(0));
        assert_eq!(
            k.stick(ms(300)),
            Stick::new(0.0, 1.0),
            "waiting for the repeat delay"
        );
        // Repeats (as presses, like most terminals send them) keep it held.
        let mut last = 0;
        for t in (500..1500).step_by(33) {
            k.key(Direction::Up, KeyEventKind::Press, ms(t));
            assert_eq!(k.stick(ms(t + 10)), Stick::new(0.0, 1.0));
            last = t;
        }
        // Released once the repeat hold after the last repeat runs out.
        assert_eq!(k.stick(ms(last + 119)), Stick::new(0.0, 1.0));
        assert_eq!(k.stick(ms(last + 121)), Stick::NEUTRAL);
    }

    #[test]
    fn a_single_tap_ends_after_the_first_hold() {
        let mut k = KeyStick::new(&Keyboard::default());
        k.key(Direction::Left, KeyEventKind::Press, ms(1000));
        assert_eq!(k.stick(ms(1549)), Stick::new(-1.0, 0.0));
        assert_eq!(k.stick(ms(1551)), Stick::NEUTRAL);
    }

    #[test]
    fn a_release_event_ends_the_hold_at_once() {
        let mut k = KeyStick::new(&Keyboard::default());
        k.key(Direction::Right, KeyEventKind::Press, ms(0));
        k.key(Direction::Right, KeyEventKind::Release, ms(40));
        assert_eq!(k.stick(ms(41)), Stick::NEUTRAL);
    }

    #[test]
    fn two_keys_make_a_diagonal_and_opposites_cancel() {
        let mut k = KeyStick::new(&Keyboard {
            deflection: 0.5,
            ..Keyboard::default()
        });
        k.key(Direction::Up, KeyEventKind::Press, ms(0));
        k.key(Direction::Left, KeyEventKind::Press, ms(0));
        assert_eq!(k.stick(ms(10)), Stick::new(-0.5, 0.5));
        k.key(Direction::Right, KeyEventKind::Press, ms(10));
        assert_eq!(k.stick(ms(20)), Stick::new(0.0, 0.5));
        k.release_all();
        assert_eq!(k.stick(ms(20)), Stick::NEUTRAL);
    }
}
