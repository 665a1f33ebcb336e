//! The preference questionnaire on screen, after a task's last trial: one question at a time,
//! the methods by the neutral labels the participant knew, then an optional comment. Input is
//! abstract ([`Input`]), so the keyboard and the gamepad drive it alike; every answer is
//! handed out as it is given, so the caller writes it at once. A questionnaire broken off is
//! resumed ([`QuestionnaireForm::resume`]) at its first unanswered question, the answers given
//! before shown on their pages and changeable (← goes back to them).

use crate::core::questionnaire::{Label, QUESTIONS, Question, Questionnaire, choices};
use crate::tui::theme::Theme;
use ratatui::Frame;
use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, BorderType, Clear, Paragraph, Wrap};

/// What the participant did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// The previous choice (↑, the D-pad's up).
    Up,
    /// The next choice (↓, the D-pad's down).
    Down,
    /// Choose (Enter, the gamepad's Start).
    Confirm,
    /// Back to the previous question (Backspace with an empty comment, the D-pad's left).
    Back,
    /// A character of the comment (keyboard only).
    Char(char),
    /// Delete the comment's last character.
    Delete,
}

/// What an input produced.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    Nothing,
    /// The participant chose `label` (`method`) for question `question`.
    Answered {
        question: u8,
        label: String,
        method: String,
    },
    /// The questionnaire is done, with the comment if one was written.
    Done {
        comment: Option<String>,
    },
}

/// Longest comment kept.
pub const MAX_COMMENT: usize = 2000;

#[derive(Debug, Clone, PartialEq)]
pub struct QuestionnaireForm {
    task_title: String,
    labels: Vec<Label>,
    /// Index into [`QUESTIONS`]; `QUESTIONS.len()` is the comment page.
    page: usize,
    /// The highlighted choice on each question's page.
    selected: [usize; QUESTIONS.len()],
    /// The method answered on each question's page, before (a resumed questionnaire) or now.
    given: [Option<String>; QUESTIONS.len()],
    /// It goes on from a questionnaire broken off.
    resumed: bool,
    comment: String,
}

impl QuestionnaireForm {
    pub fn new(task_title: &str, labels: Vec<Label>) -> QuestionnaireForm {
        QuestionnaireForm {
            task_title: task_title.to_string(),
            labels,
            page: 0,
            selected: [0; QUESTIONS.len()],
            given: Default::default(),
            resumed: false,
            comment: String::new(),
        }
    }

    /// Goes on from what was answered before (`earlier`, the questionnaire's files so far):
    /// each earlier answer highlighted on its page, the comment as written, and the first
    /// unanswered question on screen (the comment page when all are answered). With nothing
    /// answered it is [`QuestionnaireForm::new`].
    pub fn resume(
        task_title: &str,
        labels: Vec<Label>,
        earlier: Option<&Questionnaire>,
    ) -> QuestionnaireForm {
        let mut f = QuestionnaireForm::new(task_title, labels);
        let Some(earlier) = earlier else {
            return f;
        };
        for (page, q) in QUESTIONS.iter().enumerate() {
            let Some((_, method)) = earlier.answers.iter().find(|(n, _)| *n == q.number) else {
                continue;
            };
            if let Some(i) = choices(&f.labels, q)
                .iter()
                .position(|l| &l.method == method)
            {
                f.selected[page] = i;
                f.given[page] = Some(method.clone());
            }
        }
        f.comment = earlier.comment.clone().unwrap_or_default();
        f.page = f
            .given
            .iter()
            .position(Option::is_none)
            .unwrap_or(QUESTIONS.len());
        f.resumed = f.page > 0 || !f.comment.is_empty();
        f
    }

    /// The method answered to question `number`, before or now.
    pub fn given(&self, number: u8) -> Option<&str> {
        QUESTIONS
            .iter()
            .position(|q| q.number == number)
            .and_then(|i| self.given[i].as_deref())
    }

    fn question(&self) -> Option<&'static Question> {
        QUESTIONS.get(self.page)
    }

    /// The question on screen, `None` on the comment page.
    pub fn current(&self) -> Option<u8> {
        self.question().map(|q| q.number)
    }

    pub fn input(&mut self, input: Input) -> Step {
        let Some(question) = self.question() else {
            return self.comment_input(input);
        };
        let offered = choices(&self.labels, question);
        let n = offered.len();
        let sel = &mut self.selected[self.page];
        match input {
            Input::Up if n > 0 => *sel = (*sel + n - 1) % n,
            Input::Down if n > 0 => *sel = (*sel + 1) % n,
            Input::Back => self.page = self.page.saturating_sub(1),
            Input::Confirm => {
                if let Some(chosen) = offered.get(*sel) {
                    self.given[self.page] = Some(chosen.method.clone());
                    let step = Step::Answered {
                        question: question.number,
                        label: chosen.label.clone(),
                        method: chosen.method.clone(),
                    };
                    self.page += 1;
                    return step;
                }
                // Nothing to choose from: go on.
                self.page += 1;
            }
            _ => {}
        }
        Step::Nothing
    }

    fn comment_input(&mut self, input: Input) -> Step {
        match input {
            Input::Confirm => {
                let text = self.comment.trim();
                return Step::Done {
                    comment: (!text.is_empty()).then(|| text.to_string()),
                };
            }
            Input::Char(c) if !c.is_control() && self.comment.chars().count() < MAX_COMMENT => {
                self.comment.push(c)
            }
            Input::Delete => {
                self.comment.pop();
            }
            Input::Back if self.comment.is_empty() => self.page = QUESTIONS.len() - 1,
            _ => {}
        }
        Step::Nothing
    }

    pub fn render(&self, theme: &Theme, frame: &mut Frame, area: Rect) {
        if area.width < 4 || area.height < 3 {
            return;
        }
        let w = area.width.min(72);
        let h = area.height.min(16);
        let rect = Rect::new(
            area.x + (area.width - w) / 2,
            area.y + (area.height - h) / 2,
            w,
            h,
        );
        let mut lines = vec![Line::raw("")];
        let title;
        match self.question() {
            Some(q) => {
                title = format!(
                    " {} · question {} of {} ",
                    self.task_title,
                    q.number,
                    QUESTIONS.len()
                );
                lines.push(Line::styled(format!(" {}", q.text), theme.accent()));
                lines.push(Line::raw(""));
                let given = self.given[self.page].as_deref();
                for (i, l) in choices(&self.labels, q).iter().enumerate() {
                    let on = i == self.selected[self.page];
                    let (mark, style) = if on {
                        ("▶ ", theme.highlight(crate::core::Initiator::Llm.into()))
                    } else {
                        ("  ", theme.base())
                    };
                    let mut spans = vec![
                        Span::raw("   "),
                        Span::styled(format!("{mark}{}", l.label), style),
                    ];
                    if given == Some(l.method.as_str()) {
                        spans.push(Span::styled("  ✓ your answer", theme.muted()));
                    }
                    lines.push(Line::from(spans));
                }
                if self.resumed {
                    lines.push(Line::raw(""));
                    lines.push(Line::styled(
                        " Your earlier answers are kept: ← to see or change them.",
                        theme.muted(),
                    ));
                }
                lines.push(Line::raw(""));
                lines.push(Line::styled(
                    " ↑↓ choose  Enter (Start) confirm  ← back",
                    theme.muted(),
                ));
            }
            None => {
                title = format!(" {} · your comments ", self.task_title);
                lines.push(Line::styled(
                    " Anything else about the methods? (optional)",
                    theme.accent(),
                ));
                lines.push(Line::raw(""));
                lines.push(Line::from(vec![
                    Span::raw(" "),
                    Span::styled(format!("{}▏", self.comment), theme.base()),
                ]));
                lines.push(Line::raw(""));
                lines.push(Line::styled(" Enter (Start) finish", theme.muted()));
            }
        }
        let block = Block::bordered()
            .border_type(BorderType::Rounded)
            .border_style(theme.border())
            .title(Line::styled(title, theme.accent()));
        frame.render_widget(Clear, rect);
        frame.render_widget(
            Paragraph::new(lines)
                .wrap(Wrap { trim: false })
                .block(block)
                .style(theme.base()),
            rect,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::questionnaire::labels;

    fn form() -> QuestionnaireForm {
        let methods: Vec<String> = ["lams", "grouped", "heuristic"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        QuestionnaireForm::new("Water pouring", labels(&methods))
    }

    #[test]
    fn five_answers_then_a_comment() {
        let mut f = form();
        let mut answers = Vec::new();
        for _ in 0..5 {
            // The second choice every time.
            f.input(Input::Down);
            if let Step::Answered {
                question, method, ..
            } = f.input(Input::Confirm)
            {
                answers.push((question, method));
            }
        }
        assert_eq!(
            answers,
            [
                (1, "grouped".to_string()),
                (2, "grouped".to_string()),
                (3, "grouped".to_string()),
                // Grouped Mapping is not offered in question 4: B is the second choice there.
                (4, "heuristic".to_string()),
                (5, "grouped".to_string())
            ]
        );
        assert_eq!(f.current(), None);
        for c in "ok\u{7}".chars() {
            f.input(Input::Char(c));
        }
        assert_eq!(
            f.input(Input::Confirm),
            Step::Done {
                comment: Some("ok".into())
            }
        );
    }

    #[test]
    fn back_returns_to_the_previous_question_and_an_empty_comment_is_none() {
        let mut f = form();
        f.input(Input::Confirm);
        assert_eq!(f.current(), Some(2));
        f.input(Input::Back);
        assert_eq!(f.current(), Some(1));
        for _ in 0..5 {
            f.input(Input::Confirm);
        }
        f.input(Input::Char(' '));
        assert_eq!(f.input(Input::Confirm), Step::Done { comment: None });
    }

    fn earlier(answers: &[(u8, &str)], comment: Option<&str>) -> Questionnaire {
        let methods: Vec<String> = ["lams", "grouped", "heuristic"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        Questionnaire {
            file: "q.jsonl".into(),
            participant: "P01".into(),
            task: "water-pouring".into(),
            started: String::new(),
            labels: labels(&methods),
            answers: answers.iter().map(|(n, m)| (*n, m.to_string())).collect(),
            comment: comment.map(str::to_string),
            complete: false,
            merged: Vec::new(),
        }
    }

    fn screen(f: &QuestionnaireForm) -> String {
        let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(80, 24)).unwrap();
        t.draw(|fr| f.render(&Theme::default(), fr, fr.area()))
            .unwrap();
        let buf = t.backend().buffer().clone();
        (0..24)
            .map(|y| (0..80).map(|x| buf[(x, y)].symbol()).collect::<String>() + "\n")
            .collect()
    }

    #[test]
    fn a_resumed_questionnaire_starts_at_the_first_unanswered_question_earlier_answers_shown() {
        let q = earlier(&[(1, "grouped"), (2, "heuristic")], None);
        let mut f = QuestionnaireForm::resume("Water pouring", form().labels, Some(&q));
        assert_eq!(f.current(), Some(3));
        let text = screen(&f);
        assert!(text.contains("question 3 of 5"), "{text}");
        assert!(text.contains("Your earlier answers are kept"), "{text}");
        assert!(
            !text.contains("your answer"),
            "question 3 has none yet: {text}"
        );
        // Back on question 2: the earlier answer is highlighted and marked.
        f.input(Input::Back);
        assert_eq!(f.current(), Some(2));
        assert_eq!(f.given(2), Some("heuristic"));
        let text = screen(&f);
        let line = text.lines().find(|l| l.contains("your answer")).unwrap();
        assert!(line.contains("▶ B"), "{text}");
        // Changed: the new answer is handed out (and written), and the form goes on.
        f.input(Input::Up);
        assert_eq!(
            f.input(Input::Confirm),
            Step::Answered {
                question: 2,
                label: "Grouped Mapping".into(),
                method: "grouped".into()
            }
        );
        assert_eq!(f.given(2), Some("grouped"));
        assert_eq!(f.current(), Some(3));
        // Everything answered before: the comment page, with the comment as written.
        let all = earlier(
            &[
                (1, "lams"),
                (2, "lams"),
                (3, "lams"),
                (4, "lams"),
                (5, "lams"),
            ],
            Some("fine"),
        );
        let mut f = QuestionnaireForm::resume("Water pouring", form().labels, Some(&all));
        assert_eq!(f.current(), None);
        assert_eq!(
            f.input(Input::Confirm),
            Step::Done {
                comment: Some("fine".into())
            }
        );
        // Nothing before: as new.
        assert_eq!(
            QuestionnaireForm::resume("Water pouring", form().labels, None),
            form()
        );
    }

    #[test]
    fn it_draws_at_any_size() {
        let f = form();
        let theme = Theme::default();
        for (w, h) in [(0, 0), (3, 2), (10, 5), (40, 12), (80, 24), (200, 60)] {
            let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(w, h)).unwrap();
            t.draw(|fr| f.render(&theme, fr, fr.area())).unwrap();
        }
    }
}
