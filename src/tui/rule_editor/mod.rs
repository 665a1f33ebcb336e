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
//!   For that time the app needs an e-stop that is never text: the keymap's
//!   [`is_text_free_stop`] (Ctrl-Space and F12), which the editor never consumes in any mode
//!   (nor any other Ctrl, Alt or function key, so Ctrl-C still quits). The gamepad's B stops
//!   in every mode.
//!
//! Which key is which command comes from the keymap (`tui::keymap`), in the editor's
//! contexts: browsing and the examples, the reset question, typing.

mod render;
mod text;

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::core::learning::{Example, same_rule, tidy_rule};
use crate::tui::keymap::{self, EditorCommand, KeyCommand, KeyScope, is_text_free_stop};
use text::Draft;

pub use render::editor_area;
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
    match keymap::command(KeyScope::Editor, key)? {
        KeyCommand::EStop => Some(AppKey::EStop),
        KeyCommand::ReleaseStop => Some(AppKey::ReleaseStop),
        KeyCommand::Quit => Some(AppKey::Quit),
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
        let command = keymap::command(self.context(), &key);
        if self.help {
            // Any key closes the key list, except the app's e-stop and its release (Space and
            // Enter): they stay what they are.
            if matches!(command, Some(KeyCommand::EStop | KeyCommand::ReleaseStop)) {
                return EditorOutcome::Ignored;
            }
            self.help = false;
            return EditorOutcome::Nothing;
        }
        if let Mode::Typing { draft, .. } = &mut self.mode
            && let KeyCode::Char(c) = key.code
            && !c.is_control()
        {
            let typed = draft.insert(c);
            if !typed {
                self.problem(&format!("A rule holds at most {MAX_RULE_CHARS} characters"));
            }
            return EditorOutcome::Nothing;
        }
        let Some(KeyCommand::Editor(command)) = command else {
            // A key while typing is the text's, even one that does nothing.
            return if self.wants_text() {
                EditorOutcome::Nothing
            } else {
                EditorOutcome::Ignored
            };
        };
        if command == EditorCommand::Keys {
            self.help = true;
            return EditorOutcome::Nothing;
        }
        match self.mode {
            Mode::Browsing => self.browse_key(command),
            Mode::Typing { .. } => self.typing_key(command),
            Mode::ConfirmReset => self.confirm_key(command),
            Mode::Examples { .. } => self.examples_key(command),
        }
    }

    /// Where the keys are read, for the keymap.
    fn context(&self) -> KeyScope {
        match self.mode {
            Mode::Browsing | Mode::Examples { .. } => KeyScope::Editor,
            Mode::Typing { .. } => KeyScope::Typing,
            Mode::ConfirmReset => KeyScope::Confirm,
        }
    }

    fn browse_key(&mut self, command: EditorCommand) -> EditorOutcome {
        let n = self.rules.len();
        match command {
            EditorCommand::Up => self.selected = self.selected.saturating_sub(1),
            EditorCommand::Down => {
                self.selected = (self.selected + 1).min(n.saturating_sub(1));
            }
            EditorCommand::PageUp => self.selected = self.selected.saturating_sub(5),
            EditorCommand::PageDown => self.selected = (self.selected + 5).min(n.saturating_sub(1)),
            EditorCommand::First => self.selected = 0,
            EditorCommand::Last => self.selected = n.saturating_sub(1),
            EditorCommand::Edit => {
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
            EditorCommand::Add => {
                self.mode = Mode::Typing {
                    target: None,
                    draft: Draft::new(""),
                };
                self.message = None;
            }
            EditorCommand::Delete => {
                if self.selected >= n {
                    self.problem("No rule to delete");
                    return EditorOutcome::Nothing;
                }
                let mut rules = self.rules.clone();
                rules.remove(self.selected);
                let number = self.selected + 1;
                return self.commit(rules, format!("Rule {number} deleted · u undoes"));
            }
            EditorCommand::Reset => {
                if n == 0 {
                    self.problem("There are no rules to reset");
                } else {
                    self.mode = Mode::ConfirmReset;
                    self.message = None;
                }
            }
            EditorCommand::Undo => {
                let Some(previous) = self.undo.pop() else {
                    self.problem("Nothing to undo");
                    return EditorOutcome::Nothing;
                };
                self.rules = previous;
                self.clamp_selection();
                self.say(&format!("Undone · {} more to undo", self.undo.len()));
                return EditorOutcome::Changed(self.rules.clone());
            }
            EditorCommand::Examples => {
                self.mode = Mode::Examples { scroll: 0 };
                self.message = None;
            }
            EditorCommand::Close => return EditorOutcome::Close,
            _ => return EditorOutcome::Ignored,
        }
        EditorOutcome::Nothing
    }

    fn typing_key(&mut self, command: EditorCommand) -> EditorOutcome {
        let Mode::Typing { target, draft } = &mut self.mode else {
            return EditorOutcome::Ignored;
        };
        match command {
            EditorCommand::EraseBack => draft.erase_back(),
            EditorCommand::EraseForward => draft.erase_forward(),
            EditorCommand::Left => draft.left(),
            EditorCommand::Right => draft.right(),
            EditorCommand::Start => draft.home(),
            EditorCommand::End => draft.end(),
            EditorCommand::Cancel => {
                let what = if target.is_some() { "Edit" } else { "New rule" };
                self.mode = Mode::Browsing;
                self.say(&format!("{what} cancelled"));
            }
            EditorCommand::Save => {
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

    fn confirm_key(&mut self, command: EditorCommand) -> EditorOutcome {
        match command {
            EditorCommand::Yes => {
                self.mode = Mode::Browsing;
                let n = self.rules.len();
                self.commit(Vec::new(), format!("All {n} rules deleted · u undoes"))
            }
            EditorCommand::No => {
                self.mode = Mode::Browsing;
                self.say("Reset cancelled");
                EditorOutcome::Nothing
            }
            _ => EditorOutcome::Ignored,
        }
    }

    fn examples_key(&mut self, command: EditorCommand) -> EditorOutcome {
        let Mode::Examples { scroll } = &mut self.mode else {
            return EditorOutcome::Ignored;
        };
        // The render clamps the scroll to what there is to show.
        match command {
            EditorCommand::Up => *scroll = scroll.saturating_sub(1),
            EditorCommand::Down => *scroll = scroll.saturating_add(1),
            EditorCommand::PageUp => *scroll = scroll.saturating_sub(8),
            EditorCommand::PageDown => *scroll = scroll.saturating_add(8),
            EditorCommand::First => *scroll = 0,
            EditorCommand::Last => *scroll = usize::MAX / 2,
            EditorCommand::Close | EditorCommand::Examples => {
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
