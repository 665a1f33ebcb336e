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

mod render;
mod text;

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::core::learning::{Example, same_rule, tidy_rule};
use text::Draft;

pub use render::{editor_area, help};
pub use text::MAX_RULE_CHARS;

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

/// Where the editor is.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Mode {
    Browsing,
    /// Typing a rule's text: `target` is the rule being edited (its index and its text when
    /// editing began), or `None` for a new rule.
    Typing {
        target: Option<(usize, String)>,
        draft: Draft,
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
                self.mode = Mode::Typing {
                    draft: Draft::new(&text),
                    target: Some((self.selected, text)),
                };
                self.message = None;
            }
            KeyCode::Char('a') | KeyCode::Insert => {
                self.mode = Mode::Typing {
                    target: None,
                    draft: Draft::new(""),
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
        let Mode::Typing { target, draft } = &mut self.mode else {
            return EditorOutcome::Ignored;
        };
        match code {
            KeyCode::Char(c) if !c.is_control() => {
                let typed = draft.insert(c);
                if !typed {
                    self.problem(&format!("A rule holds at most {MAX_RULE_CHARS} characters"));
                }
            }
            KeyCode::Backspace => draft.erase_back(),
            KeyCode::Delete => draft.erase_forward(),
            KeyCode::Left => draft.left(),
            KeyCode::Right => draft.right(),
            KeyCode::Home => draft.home(),
            KeyCode::End => draft.end(),
            KeyCode::Esc => {
                let what = if target.is_some() { "Edit" } else { "New rule" };
                self.mode = Mode::Browsing;
                self.say(&format!("{what} cancelled"));
            }
            KeyCode::Enter => {
                let text = tidy_rule(&draft.text());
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
}
