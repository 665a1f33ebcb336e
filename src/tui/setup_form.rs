//! The trial set-up form: participant, task, layout, trial and method chosen on screen before a
//! trial starts, for experimenters who would rather not type them on the command line.

use crate::tui::theme::Theme;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::Frame;
use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, BorderType, Paragraph};

/// What a key did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormOutcome {
    Nothing,
    Start,
    Cancel,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Field {
    Participant,
    Task,
    Layout,
    Trial,
    Method,
}

const FIELDS: [Field; 5] = [
    Field::Participant,
    Field::Task,
    Field::Layout,
    Field::Trial,
    Field::Method,
];

/// Longest participant id accepted.
const MAX_ID: usize = 24;

#[derive(Debug, Clone, PartialEq)]
pub struct SetupForm {
    pub participant: String,
    /// Task names and how many layouts each has.
    tasks: Vec<(String, usize)>,
    task: usize,
    pub layout: usize,
    pub trial: u32,
    methods: Vec<String>,
    method: usize,
    field: usize,
}

impl SetupForm {
    /// A form over `tasks` (name, layout count) and `methods`, starting from the given choices
    /// (unknown names fall back to the first entry).
    pub fn new(
        tasks: Vec<(String, usize)>,
        methods: Vec<String>,
        participant: &str,
        task: &str,
        layout: usize,
        trial: u32,
        method: &str,
    ) -> SetupForm {
        let t = tasks.iter().position(|(n, _)| n == task).unwrap_or(0);
        let m = methods.iter().position(|n| n == method).unwrap_or(0);
        let mut f = SetupForm {
            participant: participant.chars().take(MAX_ID).collect(),
            tasks,
            task: t,
            layout,
            trial: trial.clamp(1, 99),
            methods,
            method: m,
            field: 0,
        };
        f.layout = f.layout.min(f.layouts().saturating_sub(1));
        f
    }

    pub fn task(&self) -> &str {
        self.tasks.get(self.task).map_or("", |(n, _)| n.as_str())
    }

    pub fn method(&self) -> &str {
        self.methods.get(self.method).map_or("", String::as_str)
    }

    fn layouts(&self) -> usize {
        self.tasks.get(self.task).map_or(1, |(_, n)| (*n).max(1))
    }

    fn step(&mut self, forward: bool) {
        let cycle = |i: usize, n: usize| {
            if n == 0 {
                0
            } else if forward {
                (i + 1) % n
            } else {
                (i + n - 1) % n
            }
        };
        match FIELDS[self.field] {
            Field::Participant => {}
            Field::Task => {
                self.task = cycle(self.task, self.tasks.len());
                self.layout = self.layout.min(self.layouts() - 1);
            }
            Field::Layout => self.layout = cycle(self.layout, self.layouts()),
            Field::Trial => {
                self.trial = if forward {
                    (self.trial % 99) + 1
                } else {
                    (self.trial + 97) % 99 + 1
                }
            }
            Field::Method => self.method = cycle(self.method, self.methods.len()),
        }
    }

    pub fn key(&mut self, key: KeyEvent) -> FormOutcome {
        if key.modifiers.contains(KeyModifiers::CONTROL) && matches!(key.code, KeyCode::Char('c')) {
            return FormOutcome::Cancel;
        }
        match key.code {
            KeyCode::Esc => return FormOutcome::Cancel,
            KeyCode::Enter if !self.participant.trim().is_empty() && !self.methods.is_empty() => {
                return FormOutcome::Start;
            }
            KeyCode::Up | KeyCode::BackTab => {
                self.field = (self.field + FIELDS.len() - 1) % FIELDS.len()
            }
            KeyCode::Down | KeyCode::Tab => self.field = (self.field + 1) % FIELDS.len(),
            KeyCode::Left => self.step(false),
            KeyCode::Right => self.step(true),
            KeyCode::Backspace if FIELDS[self.field] == Field::Participant => {
                self.participant.pop();
            }
            KeyCode::Char(c)
                if FIELDS[self.field] == Field::Participant
                    && (c.is_ascii_alphanumeric() || c == '-' || c == '_')
                    && self.participant.chars().count() < MAX_ID =>
            {
                self.participant.push(c);
            }
            _ => {}
        }
        FormOutcome::Nothing
    }

    pub fn render(&self, theme: &Theme, frame: &mut Frame) {
        let area = frame.area();
        frame.render_widget(Block::new().style(theme.base()), area);
        let w = area.width.min(60);
        let h = area.height.min(13);
        let rect = Rect::new(
            area.x + (area.width - w) / 2,
            area.y + (area.height - h) / 2,
            w,
            h,
        );
        let value = |f: Field| -> String {
            match f {
                Field::Participant => format!("{}▏", self.participant),
                Field::Task => self.task().to_string(),
                Field::Layout => format!("{} of 0–{}", self.layout, self.layouts() - 1),
                Field::Trial => self.trial.to_string(),
                Field::Method => self.method().to_string(),
            }
        };
        let label = |f: Field| match f {
            Field::Participant => "participant",
            Field::Task => "task",
            Field::Layout => "layout",
            Field::Trial => "trial",
            Field::Method => "method",
        };
        let mut lines = vec![Line::raw("")];
        for (i, f) in FIELDS.iter().enumerate() {
            let on = i == self.field;
            let style = if on {
                theme.highlight(crate::core::Initiator::Llm.into())
            } else {
                theme.base()
            };
            let arrows = if on && *f != Field::Participant {
                ("◀ ", " ▶")
            } else {
                ("  ", "  ")
            };
            lines.push(Line::from(vec![
                Span::styled(format!(" {:>12}  ", label(*f)), theme.muted()),
                Span::styled(format!("{}{}{}", arrows.0, value(*f), arrows.1), style),
            ]));
        }
        lines.push(Line::raw(""));
        let hint = if self.participant.trim().is_empty() {
            Line::styled(" type a participant id", theme.warning())
        } else {
            Line::styled(
                " ↑↓ field  ◀▶ change  Enter start  Esc cancel",
                theme.muted(),
            )
        };
        lines.push(hint);
        let block = Block::bordered()
            .border_type(BorderType::Rounded)
            .border_style(theme.border())
            .title(Line::styled(" New trial ", theme.accent()));
        frame.render_widget(Paragraph::new(lines).block(block), rect);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(code: KeyCode) -> KeyEvent {
        KeyEvent::new(code, KeyModifiers::NONE)
    }

    fn form() -> SetupForm {
        SetupForm::new(
            vec![("water-pouring".into(), 4), ("book-storage".into(), 4)],
            vec!["manual".into(), "grouped".into(), "lams".into()],
            "",
            "book-storage",
            9,
            0,
            "lams",
        )
    }

    #[test]
    fn the_form_chooses_and_keeps_choices_in_range() {
        let mut f = form();
        assert_eq!(
            (f.task(), f.layout, f.trial, f.method()),
            ("book-storage", 3, 1, "lams")
        );
        assert_eq!(
            f.key(key(KeyCode::Enter)),
            FormOutcome::Nothing,
            "no participant yet"
        );
        for c in "P03".chars() {
            f.key(key(KeyCode::Char(c)));
        }
        f.key(key(KeyCode::Char('/')));
        assert_eq!(f.participant, "P03");
        f.key(key(KeyCode::Down));
        f.key(key(KeyCode::Right));
        assert_eq!(f.task(), "water-pouring");
        f.key(key(KeyCode::Down));
        f.key(key(KeyCode::Right));
        assert_eq!(f.layout, 0, "wraps");
        f.key(key(KeyCode::Down));
        f.key(key(KeyCode::Left));
        assert_eq!(f.trial, 99);
        f.key(key(KeyCode::Right));
        f.key(key(KeyCode::Right));
        assert_eq!(f.trial, 2);
        f.key(key(KeyCode::Down));
        f.key(key(KeyCode::Right));
        assert_eq!(f.method(), "manual");
        assert_eq!(f.key(key(KeyCode::Enter)), FormOutcome::Start);
        assert_eq!(f.key(key(KeyCode::Esc)), FormOutcome::Cancel);
    }

    #[test]
    fn the_form_draws_at_any_size() {
        let f = form();
        let theme = Theme::default();
        for (w, h) in [(0, 0), (1, 1), (10, 3), (40, 12), (80, 24), (200, 60)] {
            let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(w, h)).unwrap();
            t.draw(|fr| f.render(&theme, fr)).unwrap();
        }
    }
}
