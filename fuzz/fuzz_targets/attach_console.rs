//! What a console reads from the session, as `lams attach` reads it: length-prefixed
//! `ToConsole` messages in pieces of any size (`console::next`, at most 16 MiB a message, a
//! longer claim refused before anything is read, a shorter one buffered only as its bytes
//! come), each screen shown (`Console::show`) and drawn on an 80×24 terminal, and a key pressed
//! on it as the experimenter would (the input's first byte picks which).
#![no_main]
lams_fuzz::capped!();

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use lams::runtime::attach::console::{Console, Heard, next};
use lams::store::config::Keyboard;
use lams::tui::theme::Theme;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use std::time::Duration;

const KEYS: [KeyCode; 10] = [
    KeyCode::Enter,
    KeyCode::Esc,
    KeyCode::Tab,
    KeyCode::Up,
    KeyCode::Down,
    KeyCode::Char('r'),
    KeyCode::Char('e'),
    KeyCode::Char('s'),
    KeyCode::Char('?'),
    KeyCode::Char(' '),
];

fuzz_target!(|data: &[u8]| {
    let key = KEYS[usize::from(data.first().copied().unwrap_or(0)) % KEYS.len()];
    let mut stream = lams_fuzz::Pieces::from_input(data);
    let mut console = Console::new(&Keyboard::default());
    let theme = Theme::default();
    let mut terminal = Terminal::new(TestBackend::new(80, 24)).expect("a test terminal");
    let mut at = Duration::ZERO;
    // At most one message per 4 bytes of length.
    for _ in 0..=data.len() / 4 {
        match lams_fuzz::now(next(&mut stream)) {
            Ok(Some(Heard::Screen(screen))) => {
                console.show(screen);
                terminal
                    .draw(|f| console.draw(&theme, f))
                    .expect("a test terminal draws");
                at += Duration::from_millis(100);
                let _ = console.key(KeyEvent::new(key, KeyModifiers::NONE), at);
                terminal
                    .draw(|f| console.draw(&theme, f))
                    .expect("a test terminal draws");
            }
            Ok(Some(Heard::Bye(_))) | Ok(None) | Err(_) => break,
        }
    }
});
