//! The experimenter's screen between the trials of a study: who and what comes next, how far
//! the participant is, what happened to the trials before, and the keys to start the next
//! trial, repeat the last one, skip the next one with a reason, bring the arm back to the start
//! pose, or pause the study. On the terminal at the robot PC the method is shown only when
//! the screen is not blind; the experimenter's consoles show the same screen, sent to them as it
//! is (hence serde), with the method always (only the participant's screen is blind).

use crate::study::schedule::{ScheduledTrial, TrialStatus};
use crate::tui::keymap::{self, KeyCommand, KeyScope};
use crate::tui::theme::Theme;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::Frame;
use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, BorderType, Clear, Paragraph};
use serde::{Deserialize, Serialize};

/// What the experimenter chose.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StudyChoice {
    Nothing,
    /// Run the next trial.
    Start,
    /// Run the last settled trial again (its log is kept and marked repeated).
    RepeatLast,
    /// Skip the next trial, for this reason.
    Skip(String),
    /// The hold-to-run key for bringing the arm to the start pose: held (true) or let go.
    Home(bool),
    /// Stop here; the same command resumes.
    Pause,
    /// The emergency stop (Space outside a typed reason, F12, Ctrl-Space).
    EStop,
    /// Enter while the stop is latched: release it (where the rule lets it).
    ReleaseStop,
}

/// Longest skip reason kept.
pub const MAX_REASON: usize = 200;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyScreen {
    schedule: Vec<ScheduledTrial>,
    status: Vec<TrialStatus>,
    /// Whether the participant's screen is blind: the method names are hidden on the terminal
    /// at the robot PC (the participant can see this screen), never on a console.
    pub blind: bool,
    /// Shown on an experimenter's console (set there, never sent): the method is shown, and
    /// the keys are the console's.
    #[serde(skip)]
    pub console: bool,
    /// Typing a skip reason (on this screen only: a console types its own).
    #[serde(skip)]
    reason: Option<String>,
    /// A line about the arm (e.g. "at the start pose", "2.4 cm from the start").
    pub arm: String,
    /// The e-stop, while it is latched: where it was pressed and how it is released. Nothing
    /// is chosen on the screen while it holds but the release (and pausing).
    #[serde(default)]
    pub stop: Option<String>,
}

impl StudyScreen {
    pub fn new(schedule: Vec<ScheduledTrial>, status: Vec<TrialStatus>, blind: bool) -> Self {
        StudyScreen {
            schedule,
            status,
            blind,
            reason: None,
            arm: String::new(),
            stop: None,
            console: false,
        }
    }

    /// Takes in the study screen as the session shows it (its trials, their progress, blind,
    /// the arm's line), keeping the skip reason being typed here: how a console follows it.
    pub fn follow(&mut self, shown: StudyScreen) {
        let reason = self.reason.take();
        let console = self.console;
        *self = StudyScreen {
            reason,
            console,
            ..shown
        };
    }

    /// The study screen as a console shows it.
    pub fn on_console(mut self) -> StudyScreen {
        self.console = true;
        self
    }

    /// The trial that runs on Start.
    pub fn next(&self) -> Option<&ScheduledTrial> {
        crate::study::schedule::next(&self.status).and_then(|i| self.schedule.get(i))
    }

    /// The last settled trial before the next one (what Repeat runs again).
    pub fn last_settled(&self) -> Option<&ScheduledTrial> {
        let end = crate::study::schedule::next(&self.status).unwrap_or(self.status.len());
        (0..end)
            .rev()
            .find(|i| self.status[*i].is_settled())
            .map(|i| &self.schedule[i])
    }

    /// A skip reason is being typed (every key is text then, Space included).
    pub fn typing(&self) -> bool {
        self.reason.is_some()
    }

    pub fn settled(&self) -> usize {
        self.status.iter().filter(|s| s.is_settled()).count()
    }

    pub fn key(&mut self, key: KeyEvent) -> StudyChoice {
        // The stops first, as on every screen: Space only outside a typed reason.
        let stop = if self.typing() {
            keymap::is_text_free_stop(&key)
        } else {
            keymap::command(KeyScope::Main, &key) == Some(KeyCommand::EStop)
        };
        if stop {
            return StudyChoice::EStop;
        }
        if self.stop.is_some()
            && keymap::command(KeyScope::Main, &key) == Some(KeyCommand::ReleaseStop)
        {
            return StudyChoice::ReleaseStop;
        }
        if let Some(reason) = self.reason.as_mut() {
            match key.code {
                KeyCode::Enter if !reason.trim().is_empty() => {
                    let r = reason.trim().to_string();
                    self.reason = None;
                    return StudyChoice::Skip(r);
                }
                KeyCode::Esc => self.reason = None,
                KeyCode::Backspace => {
                    reason.pop();
                }
                KeyCode::Char(c)
                    if !key.modifiers.contains(KeyModifiers::CONTROL)
                        && !c.is_control()
                        && reason.chars().count() < MAX_REASON =>
                {
                    reason.push(c)
                }
                _ => {}
            }
            return StudyChoice::Nothing;
        }
        // The screen's keys are the keymap's (its hint lists them from there too); Ctrl-C
        // pauses the study, and on a console `q` closes the console (the console hears a pause
        // as that).
        let choice = match keymap::command(self.scope(), &key) {
            Some(KeyCommand::Quit | KeyCommand::StudyPause) => StudyChoice::Pause,
            Some(KeyCommand::StudyStart) if self.next().is_some() => StudyChoice::Start,
            Some(KeyCommand::StudyRepeat) if self.last_settled().is_some() => {
                StudyChoice::RepeatLast
            }
            Some(KeyCommand::StudySkip) if self.next().is_some() => {
                self.reason = Some(String::new());
                StudyChoice::Nothing
            }
            Some(KeyCommand::StudyHome) => StudyChoice::Home(true),
            Some(KeyCommand::ToggleBlind) => {
                self.blind = !self.blind;
                StudyChoice::Nothing
            }
            _ => StudyChoice::Nothing,
        };
        // A latched stop holds every choice but pausing: the release comes first.
        match choice {
            StudyChoice::Start | StudyChoice::RepeatLast | StudyChoice::Skip(_)
                if self.stop.is_some() =>
            {
                StudyChoice::Nothing
            }
            choice => choice,
        }
    }

    /// Where this screen is, for its keys.
    fn scope(&self) -> KeyScope {
        if self.console {
            KeyScope::StudyConsole
        } else {
            KeyScope::Study
        }
    }

    /// The keys this screen has, as its last line lists them.
    pub fn hint(&self) -> String {
        keymap::study_hint(self.scope())
    }

    fn method(&self, t: &ScheduledTrial) -> String {
        if self.blind && !self.console && t.method.can_be_hidden() {
            "(hidden)".into()
        } else {
            t.method.to_string()
        }
    }

    pub fn render(&self, theme: &Theme, frame: &mut Frame) {
        let area = frame.area();
        frame.render_widget(Block::new().style(theme.base()), area);
        if area.width < 4 || area.height < 3 {
            return;
        }
        let w = area.width.min(76);
        let h = area.height.min(20);
        let rect = Rect::new(
            area.x + (area.width - w) / 2,
            area.y + (area.height - h) / 2,
            w,
            h,
        );
        let total = self.schedule.len();
        let mut lines = vec![Line::raw("")];
        match self.next() {
            Some(t) => {
                let per_trial = self
                    .schedule
                    .iter()
                    .filter(|o| o.task == t.task && o.trial == t.trial)
                    .count();
                lines.push(Line::from(vec![
                    Span::styled("  next  ", theme.muted()),
                    Span::styled(
                        format!(
                            "{} · {} · layout {} · trial {} · {} ({} of {per_trial})",
                            t.participant,
                            t.task,
                            t.layout,
                            t.trial,
                            self.method(t),
                            t.position
                        ),
                        theme.accent(),
                    ),
                ]));
                lines.push(Line::from(vec![
                    Span::styled("  trial ", theme.muted()),
                    Span::raw(format!("{} of {total}", t.number)),
                ]));
            }
            None => lines.push(Line::styled(
                format!("  The study is complete: {total} of {total} trials."),
                theme.ok(),
            )),
        }
        lines.push(Line::from(vec![
            Span::styled("  done  ", theme.muted()),
            Span::raw(format!("{} of {total}", self.settled())),
        ]));
        if !self.arm.is_empty() {
            lines.push(Line::from(vec![
                Span::styled("  arm   ", theme.muted()),
                Span::raw(self.arm.clone()),
            ]));
        }
        if self.console && self.blind {
            lines.push(Line::styled(
                "  The participant's screen is blind to the method.",
                theme.muted(),
            ));
        }
        if let Some(stop) = &self.stop {
            lines.push(Line::styled(format!("  ■ E-STOP — {stop}"), theme.error()));
        }
        lines.push(Line::raw(""));
        // The trials just before the next one, and what became of them.
        let end = crate::study::schedule::next(&self.status).unwrap_or(self.status.len());
        for i in end.saturating_sub(3)..end {
            let t = &self.schedule[i];
            let what = match &self.status[i] {
                TrialStatus::Done { .. } => "done".to_string(),
                TrialStatus::Skipped { reason, .. } => format!("skipped: {reason}"),
                TrialStatus::Interrupted { .. } => "interrupted".into(),
                TrialStatus::Pending => "pending".into(),
            };
            lines.push(Line::styled(
                format!(
                    "  {:>3}. {} trial {} {:<16} {what}",
                    t.number,
                    t.task,
                    t.trial,
                    self.method(t)
                ),
                theme.muted(),
            ));
        }
        if let Some(TrialStatus::Interrupted { .. }) = self.status.get(end) {
            lines.push(Line::styled(
                "  The next trial was interrupted: it runs again, its old log is kept.",
                theme.warning(),
            ));
        }
        lines.push(Line::raw(""));
        match &self.reason {
            Some(r) => {
                lines.push(Line::styled("  Why skip it?", theme.accent()));
                lines.push(Line::raw(format!("  {r}▏")));
                lines.push(Line::styled("  Enter skip  Esc back", theme.muted()));
            }
            None => lines.push(Line::styled(format!("  {}", self.hint()), theme.muted())),
        }
        let block = Block::bordered()
            .border_type(BorderType::Rounded)
            .border_style(theme.border())
            .title(Line::styled(" Study ", theme.accent()));
        frame.render_widget(Clear, rect);
        frame.render_widget(
            Paragraph::new(lines)
                .wrap(ratatui::widgets::Wrap { trim: false })
                .block(block),
            rect,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::methods::Method;
    use crate::study::plan::plan;
    use crate::study::schedule::{StudyTask, schedule};

    fn screen(status_of: impl Fn(usize) -> TrialStatus) -> StudyScreen {
        let methods = [
            Method::Lams,
            Method::StaticLlm,
            Method::Heuristic,
            Method::Grouped,
        ];
        let rows = plan(&methods, 4, 3);
        let tasks = [StudyTask {
            name: "water-pouring".into(),
            layouts: vec![0, 1, 2],
        }];
        let s = schedule(&rows, "P02", &tasks).unwrap();
        let status = (0..s.len()).map(status_of).collect();
        StudyScreen::new(s, status, true)
    }

    fn key(code: KeyCode) -> KeyEvent {
        KeyEvent::new(code, KeyModifiers::NONE)
    }

    fn text(s: &StudyScreen, w: u16, h: u16) -> String {
        let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(w, h)).unwrap();
        t.draw(|f| s.render(&Theme::default(), f)).unwrap();
        let buf = t.backend().buffer().clone();
        buf.content().iter().map(|c| c.symbol()).collect()
    }

    /// Each screen lists its own keys, from the keymap: the console has no homing and no
    /// pause (its q closes the console), and its keys do what its hint says.
    #[test]
    fn each_study_screen_lists_its_own_keys() {
        let s = screen(|_| TrialStatus::Pending);
        assert_eq!(
            s.hint(),
            "Enter start · r repeat last · s skip · h arm home (hold) · b blind · q pause"
        );
        let mut c = s.clone().on_console();
        assert_eq!(
            c.hint(),
            "Enter start · r repeat last · s skip · b participant blind · q close console"
        );
        assert_eq!(c.key(key(KeyCode::Char('h'))), StudyChoice::Nothing);
        assert_eq!(c.key(key(KeyCode::Char('q'))), StudyChoice::Pause);
        let mut t = s;
        assert_eq!(t.key(key(KeyCode::Char('h'))), StudyChoice::Home(true));
        assert_eq!(t.key(key(KeyCode::Esc)), StudyChoice::Pause);
    }

    #[test]
    fn the_stop_comes_first_and_holds_every_choice_but_pausing() {
        let mut s = screen(|i| {
            if i < 2 {
                TrialStatus::Done { file: "x".into() }
            } else {
                TrialStatus::Pending
            }
        });
        assert_eq!(s.key(key(KeyCode::Char(' '))), StudyChoice::EStop);
        assert_eq!(s.key(key(KeyCode::F(12))), StudyChoice::EStop);
        s.stop = Some("pressed at the robot PC's terminal".into());
        assert!(text(&s, 80, 24).contains("■ E-STOP — pressed at the robot PC's terminal"));
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::ReleaseStop);
        assert_eq!(s.key(key(KeyCode::Char('r'))), StudyChoice::Nothing);
        assert_eq!(s.key(key(KeyCode::Char('q'))), StudyChoice::Pause);
        // In a typed reason Space is text, F12 the stop.
        s.stop = None;
        s.key(key(KeyCode::Char('s')));
        assert_eq!(s.key(key(KeyCode::Char(' '))), StudyChoice::Nothing);
        assert_eq!(s.key(key(KeyCode::F(12))), StudyChoice::EStop);
    }

    #[test]
    fn keys_start_repeat_skip_and_pause() {
        let mut s = screen(|i| {
            if i < 2 {
                TrialStatus::Done { file: "x".into() }
            } else {
                TrialStatus::Pending
            }
        });
        assert_eq!(s.next().unwrap().number, 3);
        assert_eq!(s.last_settled().unwrap().number, 2);
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::Start);
        assert_eq!(s.key(key(KeyCode::Char('r'))), StudyChoice::RepeatLast);
        assert_eq!(s.key(key(KeyCode::Char('s'))), StudyChoice::Nothing);
        assert_eq!(
            s.key(key(KeyCode::Enter)),
            StudyChoice::Nothing,
            "a reason is needed"
        );
        for c in "arm fault".chars() {
            s.key(key(KeyCode::Char(c)));
        }
        assert_eq!(
            s.key(key(KeyCode::Enter)),
            StudyChoice::Skip("arm fault".into())
        );
        assert_eq!(s.key(key(KeyCode::Char('q'))), StudyChoice::Pause);
        assert_eq!(s.key(key(KeyCode::Char('h'))), StudyChoice::Home(true));
    }

    #[test]
    fn the_blind_screen_hides_the_method_but_grouped_mapping() {
        let mut s = screen(|_| TrialStatus::Pending);
        let next = s.next().unwrap().method;
        let next_method = next.to_string();
        let blind = text(&s, 80, 24);
        assert!(blind.contains("trial 1 of 12"), "{blind}");
        if next.can_be_hidden() {
            assert!(!blind.contains(&next_method), "{blind}");
            assert!(blind.contains("(hidden)"));
        }
        s.key(key(KeyCode::Char('b')));
        assert!(text(&s, 80, 24).contains(&next_method));
        // Any size draws.
        for (w, h) in [(0, 0), (3, 2), (10, 5), (200, 60)] {
            text(&s, w, h);
        }
    }

    #[test]
    fn a_finished_study_offers_no_start() {
        let mut s = screen(|_| TrialStatus::Done { file: "x".into() });
        assert!(s.next().is_none());
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::Nothing);
        assert!(text(&s, 80, 24).contains("The study is complete"));
    }
}
