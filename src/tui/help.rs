//! The key-help overlay: a centred popup listing the keyboard and gamepad controls.

use ratatui::Frame;
use ratatui::layout::{Margin, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Clear, Paragraph};

use crate::tui::theme::Theme;

/// Key, full description, short description (for popups narrower than the full one).
const KEYS: [(&str, &str, &str); 11] = [
    (
        "arrows, WASD",
        "push the stick (left/up/down/right) while held",
        "push the stick",
    ),
    (
        "I J K L",
        "D-pad up/left/down/right: cycle that direction's action",
        "cycle one direction",
    ),
    ("X", "next mode (Grouped Mapping)", "next mode (grouped)"),
    (
        "Space, F12",
        "emergency stop (latched; F12 and Ctrl-Space also in text)",
        "emergency stop",
    ),
    (
        "Enter",
        "release the stop, clear arm faults",
        "release the stop",
    ),
    ("?", "this help", "this help"),
    ("Esc", "close it", "close it"),
    (
        "q / Ctrl-C",
        "quit (the arm stops first)",
        "quit (arm stops)",
    ),
    (
        "t g 0 b",
        "experimenter: end trial, mark grasp, reset, blind view",
        "experimenter keys",
    ),
    (
        "r",
        "the rule editor (view, edit, prune the learned rules)",
        "rule editor",
    ),
    (
        "Gamepad",
        "left stick, D-pad, X as above; B stop; Start release",
        "B stop, Start release",
    ),
];

pub(crate) fn render(theme: &Theme, frame: &mut Frame, area: Rect) {
    let area = area.intersection(frame.area());
    if area.width < 3 || area.height < 3 {
        return;
    }
    let key_w = KEYS
        .iter()
        .map(|(k, _, _)| k.chars().count())
        .max()
        .unwrap_or(0);
    let full_w = KEYS
        .iter()
        .map(|(_, d, _)| d.chars().count())
        .max()
        .unwrap_or(0);
    // Borders and a column of padding each side.
    let frame_w = 4;
    let want_full = (key_w + 2 + full_w + frame_w) as u16;
    let use_full = area.width >= want_full;
    let lines: Vec<Line> = KEYS
        .iter()
        .map(|(key, full, short)| {
            Line::from(vec![
                Span::styled(format!("{key:<key_w$}  "), theme.accent()),
                Span::raw(if use_full { *full } else { *short }),
            ])
        })
        .collect();
    key_popup(theme, frame, area, lines, " Keys ", " ? or Esc closes ");
}

/// A bordered list of keys centred in `area`, as wide as its longest line: the help overlay
/// and the rule editor's key list.
pub(crate) fn key_popup(
    theme: &Theme,
    frame: &mut Frame,
    area: Rect,
    lines: Vec<Line>,
    title: &str,
    footer: &str,
) {
    // Borders and a column of padding each side.
    let width = lines
        .iter()
        .map(|l| l.width() as u16 + 4)
        .max()
        .unwrap_or(0)
        .min(area.width);
    let height = (lines.len() as u16 + 2).min(area.height);
    let popup = Rect::new(
        area.x + (area.width - width) / 2,
        area.y + (area.height - height) / 2,
        width,
        height,
    );
    let block = Block::bordered()
        .title(Line::styled(title.to_owned(), theme.accent()).centered())
        .title_bottom(Line::styled(footer.to_owned(), theme.muted()).centered())
        .border_style(theme.accent())
        .style(theme.base());
    let inner = block.inner(popup).inner(Margin::new(1, 0));
    // A blank column each side keeps bits of what is below from touching the popup.
    let margin = popup.outer(Margin::new(1, 0)).intersection(area);
    frame.render_widget(Clear, margin);
    frame.buffer_mut().set_style(margin, theme.base());
    frame.render_widget(block, popup);
    frame.render_widget(Paragraph::new(lines), inner);
}
