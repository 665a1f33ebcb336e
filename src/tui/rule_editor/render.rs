//! Drawing the rule editor: its bordered panel with the rules (the focused one whole, the text
//! being typed with its cursor), the examples view, the feedback line, the key hints of the
//! mode and the key list popup. Pure functions of the editor's state; any area is safe.

use ratatui::Frame;
use ratatui::layout::{Position, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Clear, Paragraph};

use super::text::{cursor_cell, wrap_chars};
use super::{Mode, RuleEditor, Tone};
use crate::tui::keymap;
use crate::tui::layout::{ellipsize, take_bottom, wrap};
use crate::tui::theme::Theme;

/// Where to draw the editor on a whole screen of `lams run`: all of it but the header row and
/// the two rows at the bottom, so the E-STOP banner, the arm's status and the LLM's state stay
/// in view while rules are edited (in both the full and the compact layout).
pub fn editor_area(screen: Rect) -> Rect {
    let top = 1.min(screen.height);
    let bottom = 2.min(screen.height - top);
    Rect::new(
        screen.x,
        screen.y.saturating_add(top),
        screen.width,
        screen.height - top - bottom,
    )
}

impl RuleEditor {
    /// Draws the editor into `area` (its own bordered panel, cleared first). Any size is safe;
    /// 40×12 and up shows everything that matters.
    pub fn render(&self, theme: &Theme, frame: &mut Frame, area: Rect) {
        let area = area.intersection(frame.area());
        if area.is_empty() {
            return;
        }
        frame.render_widget(Clear, area);
        frame.buffer_mut().set_style(area, theme.base());
        let (title, right) = match &self.mode {
            Mode::Examples { .. } => (format!(" Examples ({}) ", self.examples.len()), ""),
            Mode::Typing {
                target: Some(_), ..
            } => (format!(" Rules ({}) ", self.rules.len()), " editing "),
            Mode::Typing { target: None, .. } => {
                (format!(" Rules ({}) ", self.rules.len()), " new rule ")
            }
            Mode::ConfirmReset => (format!(" Rules ({}) ", self.rules.len()), " reset? "),
            Mode::Browsing => (format!(" Rules ({}) ", self.rules.len()), ""),
        };
        let block = Block::bordered()
            .border_style(theme.accent())
            .title(Line::styled(title, theme.accent()))
            .title(Line::styled(right, theme.warning()).right_aligned());
        let inner = block.inner(area);
        frame.render_widget(block, area);
        if inner.is_empty() {
            return;
        }
        let mut body = inner;
        let footer_lines = self.footer(theme, inner.width, if inner.height >= 10 { 2 } else { 1 });
        let footer = take_bottom(&mut body, footer_lines.len() as u16);
        let message_row = if body.height >= 4 && self.message.is_some() {
            take_bottom(&mut body, 1)
        } else {
            Rect::default()
        };
        match &self.mode {
            Mode::Examples { scroll } => self.render_examples(*scroll, theme, frame, body),
            _ => self.render_rules(theme, frame, body),
        }
        if let Some((text, tone)) = &self.message
            && !message_row.is_empty()
        {
            let style = match tone {
                Tone::Info => theme.ok(),
                Tone::Problem => theme.error(),
            };
            frame.render_widget(
                Paragraph::new(Line::styled(
                    ellipsize(text, message_row.width.into()),
                    style,
                )),
                message_row,
            );
        }
        frame.render_widget(Paragraph::new(footer_lines), footer);
        if self.help {
            render_help(theme, frame, inner);
        }
    }

    /// The key hints of the mode, short names of keys the keymap binds in that mode (a test
    /// holds them to it).
    pub(super) fn hints(&self) -> &'static [(&'static str, &'static str)] {
        match self.mode {
            Mode::Browsing if self.rules.is_empty() => &[
                ("a", "add"),
                ("u", "undo"),
                ("x", "examples"),
                ("Esc", "close"),
            ],
            Mode::Browsing => &[
                ("e", "edit"),
                ("a", "add"),
                ("d", "delete"),
                ("u", "undo"),
                ("R", "reset all"),
                ("x", "examples"),
                ("Esc", "close"),
                ("?", "keys"),
                ("↑↓", "select"),
            ],
            Mode::Typing { .. } => &[
                ("Enter", "save"),
                ("Esc", "cancel"),
                ("Ctrl-Space/F12", "stop"),
                ("←→", "move"),
            ],
            Mode::Examples { .. } => &[("↑↓", "scroll"), ("Esc", "back to rules")],
            Mode::ConfirmReset => &[("y", "yes"), ("n", "no")],
        }
    }

    /// The key hints of the mode, on at most `max_rows` rows of `width`; hints that do not fit
    /// are left out (the help lists them all).
    fn footer(&self, theme: &Theme, width: u16, max_rows: usize) -> Vec<Line<'static>> {
        let room = usize::from(width);
        if let Mode::ConfirmReset = self.mode {
            let n = self.rules.len();
            let answers: Vec<String> = self
                .hints()
                .iter()
                .map(|(key, what)| format!("{key} {what}"))
                .collect();
            let text = format!(" Delete all {n} rules? {} ", answers.join(" · "));
            return vec![Line::styled(ellipsize(&text, room), theme.error_badge())];
        }
        let hints = self.hints();
        let mut lines: Vec<Line<'static>> = Vec::new();
        let mut spans: Vec<Span<'static>> = Vec::new();
        let mut used = 0usize;
        for (key, what) in hints {
            let sep = if spans.is_empty() { "" } else { " · " };
            let w = sep.chars().count() + key.chars().count() + 1 + what.chars().count();
            if used + w > room && !spans.is_empty() {
                lines.push(Line::from(std::mem::take(&mut spans)));
                used = 0;
                if lines.len() == max_rows {
                    return lines;
                }
                let w = w - sep.chars().count();
                if w > room {
                    continue;
                }
                used = w;
            } else if used + w > room {
                continue;
            } else {
                used += w;
                spans.push(Span::styled(sep, theme.muted()));
            }
            spans.push(Span::styled(*key, theme.accent()));
            spans.push(Span::styled(format!(" {what}"), theme.muted()));
        }
        if !spans.is_empty() || lines.is_empty() {
            lines.push(Line::from(spans));
        }
        lines
    }

    fn render_rules(&self, theme: &Theme, frame: &mut Frame, area: Rect) {
        if area.is_empty() {
            return;
        }
        let typing = match &self.mode {
            Mode::Typing { target, draft } => Some((
                target.as_ref().map(|(i, _)| *i),
                draft.chars(),
                draft.cursor(),
            )),
            _ => None,
        };
        let adding = matches!(typing, Some((None, _, _)));
        let count = self.rules.len() + usize::from(adding);
        if count == 0 {
            frame.render_widget(
                Paragraph::new(vec![
                    Line::styled("No rules yet.", theme.muted()),
                    Line::styled("a adds one; the LLM writes them", theme.muted()),
                    Line::styled("from the user's corrections.", theme.muted()),
                ]),
                area,
            );
            return;
        }
        let focus = match typing {
            Some((Some(i), _, _)) => i.min(count - 1),
            Some((None, _, _)) => count - 1,
            None => self.selected.min(count - 1),
        };
        let number_w = count.to_string().len();
        // A marker column, so the selection shows without colour (and in text snapshots).
        let lead_w = number_w + 3;
        let room = usize::from(area.width).saturating_sub(lead_w).max(1);
        let rows = usize::from(area.height);
        // The focused rule shows whole (as many rows as it needs, up to what is left after one
        // row for each neighbour in view); the others one row each.
        let focus_rows: Vec<(String, usize)> = match typing {
            Some((_, draft, cursor)) => {
                let mut rows: Vec<(String, usize)> = wrap_chars(draft, room)
                    .into_iter()
                    .map(|(a, b)| (draft[a..b].iter().collect(), a))
                    .collect();
                // A cursor after a full last row sits on a row of its own.
                if cursor_cell(draft, cursor, room).0 >= rows.len() {
                    rows.push((String::new(), draft.len()));
                }
                rows
            }
            None => wrap(&self.rules[focus], room)
                .into_iter()
                .map(|s| (s, 0))
                .collect(),
        };
        let focus_h = focus_rows.len().min(rows).max(1);
        // The window of rules in view: the focus and as many neighbours as fit, more after it
        // than before it.
        let others = rows - focus_h;
        let before = focus
            .min(others / 3)
            .max(others.saturating_sub(count - 1 - focus));
        let before = before.min(focus);
        let first = focus - before;
        let mut lines: Vec<Line> = Vec::with_capacity(rows);
        let mut cursor_at: Option<Position> = None;
        let selected_style = theme.base().add_modifier(Modifier::REVERSED);
        let mut i = first;
        while i < count && lines.len() < rows {
            let marker = if i == focus { '›' } else { ' ' };
            let number = Span::styled(format!("{marker}{:>number_w$}. ", i + 1), theme.accent());
            if i == focus {
                let take = focus_rows.len().min(rows - lines.len());
                let shown = if let Some((_, draft, cursor)) = typing {
                    // Keep the cursor's row in view when the text is taller than the area.
                    let (c_row, _) = cursor_cell(draft, cursor, room);
                    c_row.saturating_sub(take.saturating_sub(1))
                } else {
                    0
                };
                let shown = shown.min(focus_rows.len().saturating_sub(take));
                let first_line = lines.len();
                for (j, (text, _)) in focus_rows.iter().enumerate().skip(shown).take(take) {
                    let lead = if j == 0 {
                        number.clone()
                    } else {
                        Span::raw(" ".repeat(lead_w))
                    };
                    let style = if typing.is_some() {
                        theme.base().add_modifier(Modifier::UNDERLINED)
                    } else {
                        selected_style
                    };
                    let mut text = text.clone();
                    if typing.is_none() && j + 1 == shown + take && focus_rows.len() > shown + take
                    {
                        text = ellipsize(&format!("{text} …"), room);
                    }
                    lines.push(Line::from(vec![lead, Span::styled(text, style)]));
                }
                if let Some((_, draft, cursor)) = typing {
                    let (c_row, c_col) = cursor_cell(draft, cursor, room);
                    let pushed = lines.len() - first_line;
                    let y = first_line + c_row.saturating_sub(shown).min(pushed.saturating_sub(1));
                    let x = lead_w + c_col;
                    if x < usize::from(area.width) {
                        cursor_at = Some(Position::new(
                            area.x + x as u16,
                            area.y + u16::try_from(y).unwrap_or(0),
                        ));
                    }
                }
            } else {
                let text = self.rules.get(i).map_or("", String::as_str);
                lines.push(Line::from(vec![number, Span::raw(ellipsize(text, room))]));
            }
            i += 1;
        }
        frame.render_widget(Paragraph::new(lines), area);
        if let Some(pos) = cursor_at
            && area.contains(pos)
        {
            // The cell is marked too, for terminals (and snapshots) that hide the cursor.
            if let Some(cell) = frame.buffer_mut().cell_mut(pos) {
                cell.set_style(Style::new().add_modifier(Modifier::REVERSED));
            }
            frame.set_cursor_position(pos);
        }
    }

    fn render_examples(&self, scroll: usize, theme: &Theme, frame: &mut Frame, area: Rect) {
        if area.is_empty() {
            return;
        }
        if self.examples.is_empty() {
            frame.render_widget(
                Paragraph::new(vec![
                    Line::styled("No examples yet.", theme.muted()),
                    Line::styled("Each D-pad correction becomes one.", theme.muted()),
                ]),
                area,
            );
            return;
        }
        let room = usize::from(area.width).max(1);
        let mut lines: Vec<Line> = Vec::new();
        for (k, example) in self.examples.iter().enumerate() {
            if k > 0 {
                lines.push(Line::raw(""));
            }
            let head = format!("Example {}: ", k + 1);
            for (j, part) in wrap(&format!("{head}{}", example.answer()), room)
                .into_iter()
                .enumerate()
            {
                let style = if j == 0 { theme.accent() } else { theme.base() };
                lines.push(Line::styled(part, style));
            }
            for state_line in example.state.lines() {
                for part in wrap(state_line, room.saturating_sub(2).max(1)) {
                    lines.push(Line::from(vec![Span::raw("  "), Span::raw(part)]));
                }
            }
        }
        let rows = usize::from(area.height);
        let top = scroll.min(lines.len().saturating_sub(rows));
        let shown: Vec<Line> = lines.into_iter().skip(top).take(rows).collect();
        frame.render_widget(Paragraph::new(shown), area);
    }
}

/// The key list from the keymap, centred over the editor; descriptions are cut to fit.
fn render_help(theme: &Theme, frame: &mut Frame, area: Rect) {
    if area.width < 10 || area.height < 3 {
        return;
    }
    let keys: Vec<(String, &str)> = keymap::editor_rows(false)
        .map(|b| (b.label(), b.long))
        .collect();
    let key_w = keys
        .iter()
        .map(|(k, _)| k.chars().count())
        .max()
        .unwrap_or(0);
    let want = keys
        .iter()
        .map(|(_, d)| key_w + 2 + d.chars().count())
        .max()
        .unwrap_or(0)
        + 4;
    let width = u16::try_from(want).unwrap_or(u16::MAX).min(area.width);
    let room = usize::from(width.saturating_sub(4)).saturating_sub(key_w + 2);
    let lines: Vec<Line> = keys
        .iter()
        .map(|(k, d)| {
            Line::from(vec![
                Span::styled(format!("{k:<key_w$}  "), theme.accent()),
                Span::raw(ellipsize(d, room)),
            ])
        })
        .collect();
    crate::tui::help::key_popup(
        theme,
        frame,
        area,
        lines,
        " Rule editor keys ",
        " any key closes ",
    );
}

#[cfg(test)]
mod tests {
    use super::super::text::Draft;
    use super::*;
    use crate::tui::keymap::{BINDINGS, KeyScope};

    /// The footer's short hints name keys that the keymap binds in the mode they are shown in
    /// ("↑↓" is ↑ and ↓, "Ctrl-Space/F12" is both), so they cannot drift from the dispatch.
    #[test]
    fn the_hints_name_keys_the_mode_binds() {
        let rules = vec!["Move up.".to_owned()];
        let modes = [
            (Mode::Browsing, KeyScope::Editor, rules.clone()),
            (Mode::Browsing, KeyScope::Editor, vec![]),
            (
                Mode::Typing {
                    target: None,
                    draft: Draft::new(""),
                },
                KeyScope::Typing,
                rules.clone(),
            ),
            (Mode::ConfirmReset, KeyScope::Confirm, rules.clone()),
            (Mode::Examples { scroll: 0 }, KeyScope::Editor, rules),
        ];
        for (mode, context, rules) in modes {
            let mut editor = RuleEditor::new(rules, vec![]);
            editor.mode = mode;
            let bound: Vec<String> = BINDINGS
                .iter()
                .filter(|b| b.contexts.contains(&context))
                .flat_map(|b| b.keys)
                .map(|(k, _)| k.name())
                .collect();
            for (keys, what) in editor.hints() {
                let names: Vec<String> = if keys.contains('/') {
                    keys.split('/').map(str::to_owned).collect()
                } else if keys.chars().count() == 2 && !keys.is_ascii() {
                    keys.chars().map(String::from).collect()
                } else {
                    vec![(*keys).to_owned()]
                };
                for name in names {
                    assert!(
                        bound.contains(&name),
                        "{context:?}: the hint {keys} {what} names {name}, not bound there"
                    );
                }
            }
        }
    }
}
