//! The rule editor: the experimenter's view of the learned rules R, to select, edit in place,
//! add, delete, reset and undo them, and to read the examples the rule writer learned from.
//!
//! It is a component: a pure state machine fed key events ([`RuleEditor::key`]) and a pure
//! render into any area ([`RuleEditor::render`]). It does no I/O; a committed change comes
//! back as [`EditorOutcome::Changed`] with the whole new rule list, for the app to hand to the
//! session (which uses it at the next prediction and saves it atomically).
//!
//! # The emergency stop is never the editor's
//! The editor returns [`EditorOutcome::Ignored`] for every key it does not use, so the caller
//! can handle it as it would without the editor. In particular:
//! - Space and Enter are not editor commands outside text entry: in browsing, reset
//!   confirmation, the examples view and the key list they are `Ignored`, and the app's Space
//!   e-stop and Enter release work as always ([`app_key`]). `e` edits the selected rule.
//! - While a rule's text is being typed ([`RuleEditor::wants_text`]), Space types a space.
//!   For that time the app needs an e-stop that is never text: [`is_text_free_stop`] accepts
//!   Ctrl-Space and F12, which the editor never consumes in any mode (nor any other Ctrl, Alt
//!   or function key, so Ctrl-C still quits). The gamepad's B stops in every mode.

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use ratatui::Frame;
use ratatui::layout::{Position, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Clear, Paragraph};

use crate::core::learning::Example;
use crate::tui::render::{ellipsize, wrap};
use crate::tui::theme::Theme;

/// A rule longer than this is refused while typing: the rule writer's rules are one sentence.
pub const MAX_RULE_CHARS: usize = 400;

/// How many committed changes undo can take back.
const UNDO_DEPTH: usize = 100;

/// What a key did to the editor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EditorOutcome {
    /// Not an editor key in this mode: handle it as the app would without the editor
    /// (Space, Ctrl-Space and F12 stop the arm; Ctrl-C quits).
    Ignored,
    /// The editor used the key; only its own state changed (redraw).
    Nothing,
    /// A committed change: the new rule list, to use from the next prediction on and to save.
    Changed(Vec<String>),
    /// The experimenter closed the editor.
    Close,
}

/// Keys that stop the arm in every editor mode, text entry included: Ctrl-Space (a NUL byte,
/// which crossterm reads as Ctrl + ' ') and F12. The editor never consumes them.
pub fn is_text_free_stop(key: &KeyEvent) -> bool {
    match key.code {
        KeyCode::F(12) => true,
        KeyCode::Char(' ') | KeyCode::Char('@') => key.modifiers.contains(KeyModifiers::CONTROL),
        _ => false,
    }
}

/// What the app still does with a key the editor left alone ([`EditorOutcome::Ignored`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AppKey {
    /// Stop the arm (latched, as Space always does).
    EStop,
    /// Release a latched stop (Enter, as without the editor).
    ReleaseStop,
    /// Quit (the arm stops first).
    Quit,
}

/// The only app keys while the editor is open: the e-stop (Space, Ctrl-Space, F12), its
/// release (Enter) and quit (Ctrl-C), on press or repeat. Every other key the editor ignores
/// is dropped by the app: no stick push and no D-pad from the keyboard while rules are edited
/// (`w` or `d` typed by mistake must not move the arm); the gamepad keeps working. Call it
/// only on `Ignored`: while a text is typed, Space and Enter reach the editor.
pub fn app_key(key: &KeyEvent) -> Option<AppKey> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    let ctrl = key.modifiers.contains(KeyModifiers::CONTROL);
    match key.code {
        _ if is_text_free_stop(key) => Some(AppKey::EStop),
        KeyCode::Char(' ') if !key.modifiers.intersects(KeyModifiers::ALT) => Some(AppKey::EStop),
        KeyCode::Char('c') | KeyCode::Char('C') if ctrl => Some(AppKey::Quit),
        KeyCode::Enter if key.modifiers.is_empty() => Some(AppKey::ReleaseStop),
        _ => None,
    }
}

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

/// Where the editor is.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Mode {
    Browsing,
    /// Typing a rule's text: `target` is the rule being edited (its index and its text when
    /// editing began), or `None` for a new rule.
    Typing {
        target: Option<(usize, String)>,
        draft: Vec<char>,
        /// In characters, 0..=draft.len().
        cursor: usize,
    },
    ConfirmReset,
    Examples {
        /// The first row shown.
        scroll: usize,
    },
}

/// The rule editor's state. Build one when the editor opens, from the session's current
/// rules and examples.
#[derive(Debug, Clone)]
pub struct RuleEditor {
    rules: Vec<String>,
    examples: Vec<Example>,
    selected: usize,
    mode: Mode,
    /// Rule lists before each committed change, newest last.
    undo: Vec<Vec<String>>,
    /// One line of feedback for the last action ("Rule 2 deleted · u undoes").
    message: Option<(String, Tone)>,
    /// The key list over the editor (`?`).
    help: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tone {
    Info,
    Problem,
}

impl RuleEditor {
    pub fn new(rules: Vec<String>, examples: Vec<Example>) -> RuleEditor {
        RuleEditor {
            rules,
            examples,
            selected: 0,
            mode: Mode::Browsing,
            undo: Vec::new(),
            message: None,
            help: false,
        }
    }

    /// The rules as the editor holds them (after every committed change).
    pub fn rules(&self) -> &[String] {
        &self.rules
    }

    /// The selected rule, counted from 0; meaningless when there are no rules.
    pub fn selected(&self) -> usize {
        self.selected
    }

    /// True while a rule's text is being typed: keys are text then, Space included, so the app
    /// must not read them as commands. The e-stop then is [`is_text_free_stop`] or the gamepad.
    pub fn wants_text(&self) -> bool {
        matches!(self.mode, Mode::Typing { .. })
    }

    /// Takes in rules and examples changed outside the editor (the rule writer answered while
    /// the editor was open). A text being typed is kept; a pending reset confirmation is
    /// dropped, since it was asked about other rules; undo history is cleared, because undoing
    /// would silently throw away the rule writer's revision.
    pub fn update(&mut self, rules: Vec<String>, examples: Vec<Example>) {
        self.examples = examples;
        if rules == self.rules {
            return;
        }
        self.rules = rules;
        self.clamp_selection();
        self.undo.clear();
        if self.mode == Mode::ConfirmReset {
            self.mode = Mode::Browsing;
        }
        self.say("The rule writer revised the rules (undo history cleared)");
    }

    /// Handles one key. Only presses and repeats count; releases are `Ignored`.
    pub fn key(&mut self, key: KeyEvent) -> EditorOutcome {
        if key.kind == KeyEventKind::Release
            || is_text_free_stop(&key)
            || key
                .modifiers
                .intersects(KeyModifiers::CONTROL | KeyModifiers::ALT | KeyModifiers::SUPER)
            || matches!(key.code, KeyCode::F(_))
        {
            return EditorOutcome::Ignored;
        }
        let mut key = key;
        // Some terminals (the kitty keyboard protocol) send Shift-r as 'r' with Shift.
        if let KeyCode::Char(c) = key.code
            && c.is_ascii_lowercase()
            && key.modifiers.contains(KeyModifiers::SHIFT)
        {
            key.code = KeyCode::Char(c.to_ascii_uppercase());
        }
        if self.help {
            // Any key closes the key list, except Space and Enter: they stay the app's e-stop
            // and its release.
            if matches!(key.code, KeyCode::Char(' ') | KeyCode::Enter) {
                return EditorOutcome::Ignored;
            }
            self.help = false;
            return EditorOutcome::Nothing;
        }
        if key.code == KeyCode::Char('?') && !self.wants_text() {
            self.help = true;
            return EditorOutcome::Nothing;
        }
        match self.mode {
            Mode::Browsing => self.browse_key(key.code),
            Mode::Typing { .. } => self.typing_key(key.code),
            Mode::ConfirmReset => self.confirm_key(key.code),
            Mode::Examples { .. } => self.examples_key(key.code),
        }
    }

    fn browse_key(&mut self, code: KeyCode) -> EditorOutcome {
        let n = self.rules.len();
        match code {
            KeyCode::Up | KeyCode::Char('k') => self.selected = self.selected.saturating_sub(1),
            KeyCode::Down | KeyCode::Char('j') => {
                self.selected = (self.selected + 1).min(n.saturating_sub(1));
            }
            KeyCode::PageUp => self.selected = self.selected.saturating_sub(5),
            KeyCode::PageDown => self.selected = (self.selected + 5).min(n.saturating_sub(1)),
            KeyCode::Home | KeyCode::Char('g') => self.selected = 0,
            KeyCode::End | KeyCode::Char('G') => self.selected = n.saturating_sub(1),
            KeyCode::Char('e') => {
                let Some(text) = self.rules.get(self.selected).cloned() else {
                    self.problem("No rule to edit: a adds one");
                    return EditorOutcome::Nothing;
                };
                let draft: Vec<char> = text.chars().collect();
                self.mode = Mode::Typing {
                    cursor: draft.len(),
                    draft,
                    target: Some((self.selected, text)),
                };
                self.message = None;
            }
            KeyCode::Char('a') | KeyCode::Insert => {
                self.mode = Mode::Typing {
                    target: None,
                    draft: Vec::new(),
                    cursor: 0,
                };
                self.message = None;
            }
            KeyCode::Char('d') | KeyCode::Delete => {
                if self.selected >= n {
                    self.problem("No rule to delete");
                    return EditorOutcome::Nothing;
                }
                let mut rules = self.rules.clone();
                rules.remove(self.selected);
                let number = self.selected + 1;
                return self.commit(rules, format!("Rule {number} deleted · u undoes"));
            }
            KeyCode::Char('R') => {
                if n == 0 {
                    self.problem("There are no rules to reset");
                } else {
                    self.mode = Mode::ConfirmReset;
                    self.message = None;
                }
            }
            KeyCode::Char('u') => {
                let Some(previous) = self.undo.pop() else {
                    self.problem("Nothing to undo");
                    return EditorOutcome::Nothing;
                };
                self.rules = previous;
                self.clamp_selection();
                self.say(&format!("Undone · {} more to undo", self.undo.len()));
                return EditorOutcome::Changed(self.rules.clone());
            }
            KeyCode::Char('x') => {
                self.mode = Mode::Examples { scroll: 0 };
                self.message = None;
            }
            KeyCode::Esc | KeyCode::Char('q') => return EditorOutcome::Close,
            _ => return EditorOutcome::Ignored,
        }
        EditorOutcome::Nothing
    }

    fn typing_key(&mut self, code: KeyCode) -> EditorOutcome {
        let Mode::Typing {
            target,
            draft,
            cursor,
        } = &mut self.mode
        else {
            return EditorOutcome::Ignored;
        };
        *cursor = (*cursor).min(draft.len());
        match code {
            KeyCode::Char(c) if !c.is_control() => {
                if draft.len() >= MAX_RULE_CHARS {
                    self.message = Some((
                        format!("A rule holds at most {MAX_RULE_CHARS} characters"),
                        Tone::Problem,
                    ));
                    return EditorOutcome::Nothing;
                }
                draft.insert(*cursor, c);
                *cursor += 1;
            }
            KeyCode::Backspace if *cursor > 0 => {
                *cursor -= 1;
                draft.remove(*cursor);
            }
            KeyCode::Delete if *cursor < draft.len() => {
                draft.remove(*cursor);
            }
            KeyCode::Left => *cursor = cursor.saturating_sub(1),
            KeyCode::Right => *cursor = (*cursor + 1).min(draft.len()),
            KeyCode::Home => *cursor = 0,
            KeyCode::End => *cursor = draft.len(),
            KeyCode::Esc => {
                let what = if target.is_some() { "Edit" } else { "New rule" };
                self.mode = Mode::Browsing;
                self.say(&format!("{what} cancelled"));
            }
            KeyCode::Enter => {
                let text = normalise(&draft.iter().collect::<String>());
                let target = target.clone();
                return self.commit_text(target, text);
            }
            _ => {}
        }
        EditorOutcome::Nothing
    }

    fn commit_text(&mut self, target: Option<(usize, String)>, text: String) -> EditorOutcome {
        if text.is_empty() {
            let hint = if target.is_some() {
                "A rule cannot be empty: type one, Esc keeps the old text (d deletes)"
            } else {
                "A rule cannot be empty: type one, or Esc"
            };
            self.problem(hint);
            return EditorOutcome::Nothing;
        }
        // Where the edited rule is now: the rule writer may have revised the list meanwhile.
        let at = target.as_ref().and_then(|(i, original)| {
            if self.rules.get(*i) == Some(original) {
                Some(*i)
            } else {
                self.rules.iter().position(|r| r == original)
            }
        });
        let twin = self
            .rules
            .iter()
            .enumerate()
            .find(|(i, r)| Some(*i) != at && same_rule(r, &text))
            .map(|(i, _)| i + 1);
        if let Some(number) = twin {
            self.problem(&format!("Rule {number} already says that"));
            return EditorOutcome::Nothing;
        }
        self.mode = Mode::Browsing;
        let mut rules = self.rules.clone();
        match at {
            Some(i) if rules[i] == text => {
                self.selected = i;
                self.say("Unchanged");
                EditorOutcome::Nothing
            }
            Some(i) => {
                rules[i] = text;
                self.selected = i;
                self.commit(rules, format!("Rule {} saved · u undoes", i + 1))
            }
            None => {
                rules.push(text);
                self.selected = rules.len() - 1;
                let n = rules.len();
                self.commit(rules, format!("Rule {n} added · u undoes"))
            }
        }
    }

    fn confirm_key(&mut self, code: KeyCode) -> EditorOutcome {
        match code {
            KeyCode::Char('y') | KeyCode::Char('Y') => {
                self.mode = Mode::Browsing;
                let n = self.rules.len();
                self.commit(Vec::new(), format!("All {n} rules deleted · u undoes"))
            }
            KeyCode::Char('n') | KeyCode::Char('N') | KeyCode::Esc => {
                self.mode = Mode::Browsing;
                self.say("Reset cancelled");
                EditorOutcome::Nothing
            }
            _ => EditorOutcome::Ignored,
        }
    }

    fn examples_key(&mut self, code: KeyCode) -> EditorOutcome {
        let Mode::Examples { scroll } = &mut self.mode else {
            return EditorOutcome::Ignored;
        };
        // The render clamps the scroll to what there is to show.
        match code {
            KeyCode::Up | KeyCode::Char('k') => *scroll = scroll.saturating_sub(1),
            KeyCode::Down | KeyCode::Char('j') => *scroll = scroll.saturating_add(1),
            KeyCode::PageUp => *scroll = scroll.saturating_sub(8),
            KeyCode::PageDown => *scroll = scroll.saturating_add(8),
            KeyCode::Home | KeyCode::Char('g') => *scroll = 0,
            KeyCode::End | KeyCode::Char('G') => *scroll = usize::MAX / 2,
            KeyCode::Esc | KeyCode::Char('x') | KeyCode::Char('q') => {
                self.mode = Mode::Browsing;
            }
            _ => return EditorOutcome::Ignored,
        }
        EditorOutcome::Nothing
    }

    fn commit(&mut self, rules: Vec<String>, message: String) -> EditorOutcome {
        let before = std::mem::replace(&mut self.rules, rules);
        self.undo.push(before);
        if self.undo.len() > UNDO_DEPTH {
            self.undo.remove(0);
        }
        self.clamp_selection();
        self.say(&message);
        EditorOutcome::Changed(self.rules.clone())
    }

    fn clamp_selection(&mut self) {
        self.selected = self.selected.min(self.rules.len().saturating_sub(1));
    }

    fn say(&mut self, text: &str) {
        self.message = Some((text.to_owned(), Tone::Info));
    }

    fn problem(&mut self, text: &str) {
        self.message = Some((text.to_owned(), Tone::Problem));
    }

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

    /// The key hints of the mode, on at most `max_rows` rows of `width`; hints that do not fit
    /// are left out (the help lists them all).
    fn footer(&self, theme: &Theme, width: u16, max_rows: usize) -> Vec<Line<'static>> {
        let room = usize::from(width);
        if let Mode::ConfirmReset = self.mode {
            let n = self.rules.len();
            let text = format!(" Delete all {n} rules? y yes · n no ");
            return vec![Line::styled(ellipsize(&text, room), theme.error_badge())];
        }
        let hints: &[(&str, &str)] = match self.mode {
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
            Mode::ConfirmReset => &[],
        };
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
            Mode::Typing {
                target,
                draft,
                cursor,
            } => Some((target.as_ref().map(|(i, _)| *i), draft, *cursor)),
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

/// What each key does, by mode, for the help overlay and the README.
pub fn help() -> &'static [(&'static str, &'static str)] {
    &[
        ("↑ ↓ / k j", "select a rule (PgUp PgDn, Home End)"),
        ("e", "edit the selected rule in place"),
        ("a / Insert", "add a new rule at the end"),
        ("d / Delete", "delete the selected rule"),
        ("R", "reset: delete all rules (asks y / n)"),
        ("u", "undo the last edit, add, delete or reset"),
        ("x", "show the examples the rules were written from"),
        ("Esc / q", "close the editor (in a text: cancel)"),
        ("?", "this list (outside a text)"),
        ("typing", "← → Home End move, Backspace Delete erase"),
        ("typing", "Enter saves, Esc cancels; Space is a space"),
        ("Ctrl-Space / F12", "emergency stop, even while typing"),
    ]
}

/// The key list, centred over the editor; descriptions are cut to fit.
fn render_help(theme: &Theme, frame: &mut Frame, area: Rect) {
    if area.width < 10 || area.height < 3 {
        return;
    }
    let keys = help();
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

/// Spacing tidied: a rule is one line of words.
fn normalise(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The same rule, ignoring case, spacing and a final full stop (as the rule parser does).
fn same_rule(a: &str, b: &str) -> bool {
    let key = |s: &str| normalise(s.trim().trim_end_matches('.')).to_lowercase();
    key(a) == key(b)
}

/// Display width of one character, as the terminal lays it out.
fn char_width(c: char) -> usize {
    let mut buf = [0u8; 4];
    Span::raw(&*c.encode_utf8(&mut buf)).width()
}

/// Rows of the text being typed, so each fits in `room` cells: `(start, end)` char ranges, at
/// least one row. Rows break after a space where they can (a space may hang past the edge, as
/// in any editor), inside a word only when the word is longer than a row.
fn wrap_chars(text: &[char], room: usize) -> Vec<(usize, usize)> {
    let room = room.max(1);
    let mut rows = Vec::new();
    let mut start = 0;
    let mut used = 0;
    // Just after the last space of the current row, and the row's width up to there.
    let mut last_break: Option<(usize, usize)> = None;
    for (i, &c) in text.iter().enumerate() {
        let w = char_width(c);
        while c != ' ' && used + w > room && i > start {
            match last_break {
                Some((b, wb)) if b > start && b <= i => {
                    rows.push((start, b));
                    start = b;
                    used -= wb;
                }
                _ => {
                    rows.push((start, i));
                    start = i;
                    used = 0;
                }
            }
            last_break = None;
        }
        used += w;
        if c == ' ' {
            last_break = Some((i + 1, used));
        }
    }
    rows.push((start, text.len()));
    rows
}

/// The row and column (in cells) of the cursor before character `cursor`.
fn cursor_cell(text: &[char], cursor: usize, room: usize) -> (usize, usize) {
    let room = room.max(1);
    let rows = wrap_chars(text, room);
    for (r, &(start, end)) in rows.iter().enumerate() {
        if cursor < end || (cursor == end && r + 1 == rows.len()) {
            let col: usize = text[start..cursor.min(end)]
                .iter()
                .map(|&c| char_width(c))
                .sum();
            // At the very end of a full row the cursor sits on the next row.
            if col >= room {
                return (r + 1, 0);
            }
            return (r, col);
        }
    }
    (0, 0)
}

fn take_bottom(rect: &mut Rect, rows: u16) -> Rect {
    let rows = rows.min(rect.height);
    rect.height -= rows;
    Rect::new(rect.x, rect.y.saturating_add(rect.height), rect.width, rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cursor_follows_hard_wrapped_rows() {
        let text: Vec<char> = "abcdefgh".chars().collect();
        assert_eq!(wrap_chars(&text, 3), [(0, 3), (3, 6), (6, 8)]);
        assert_eq!(cursor_cell(&text, 0, 3), (0, 0));
        assert_eq!(cursor_cell(&text, 3, 3), (1, 0));
        assert_eq!(cursor_cell(&text, 8, 3), (2, 2));
        let full: Vec<char> = "abcdef".chars().collect();
        assert_eq!(cursor_cell(&full, 6, 3), (2, 0));
        assert_eq!(wrap_chars(&[], 3), [(0, 0)]);
        assert_eq!(cursor_cell(&[], 0, 0), (0, 0));
    }

    #[test]
    fn typed_text_wraps_after_spaces() {
        let rows = |t: &str, room| {
            let t: Vec<char> = t.chars().collect();
            wrap_chars(&t, room)
                .into_iter()
                .map(|(a, b)| t[a..b].iter().collect::<String>())
                .collect::<Vec<_>>()
        };
        assert_eq!(rows("ab cd ef", 5), ["ab cd ", "ef"]);
        assert_eq!(rows("ab cde", 4), ["ab ", "cde"]);
        assert_eq!(rows("ab cdefgh", 4), ["ab ", "cdef", "gh"]);
        let t: Vec<char> = "ab cd ef".chars().collect();
        // The cursor after a hanging space is on the next row.
        assert_eq!(cursor_cell(&t, 6, 5), (1, 0));
        assert_eq!(cursor_cell(&t, 5, 5), (1, 0));
    }

    #[test]
    fn wide_characters_take_two_cells() {
        let text: Vec<char> = "a水b".chars().collect();
        assert_eq!(wrap_chars(&text, 2), [(0, 1), (1, 2), (2, 3)]);
        assert_eq!(cursor_cell(&text, 2, 4), (0, 3));
    }

    #[test]
    fn rules_compare_like_the_rule_parser() {
        assert!(same_rule(
            "Pitch up near the bottle.",
            "pitch up  near the Bottle"
        ));
        assert!(!same_rule("Pitch up", "Pitch down"));
    }
}
