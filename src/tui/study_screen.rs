//! The experimenter's screen between the trials of a study: who and what comes next, how far
//! the participant is, what happened to the trials before, and the keys to start the next
//! trial, repeat the last one, skip the next one with a reason, bring the arm back to the start
//! pose, or pause the study. Repeat and skip ask first, naming the trial ("Repeat trial 5,
//! water-pouring, layout 1? y/n"), and the last of them can be undone (`u`) until the next
//! trial starts. On the terminal at the robot PC the method is shown only when the screen is
//! not blind; the experimenter's consoles show it always (only the participant's screen is
//! blind). The
//! experimenter's consoles show the same screen, sent to them as it is (hence serde).

use crate::study::preflight::Checklist;
use crate::study::schedule::{ScheduledTrial, TrialStatus};
use crate::study::workflow::Undo;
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
    /// Undo the last repeat or skip ([`StudyScreen::undo`]).
    Undo,
    /// Start the next trial although a pre-flight check failed (confirmed with y).
    Override,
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

/// A repeat or skip waiting for y or n.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Confirm {
    Repeat,
    Skip(String),
    /// Start although a pre-flight check failed (O, then y).
    Override,
}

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
    /// A repeat or skip asking y / n (on this screen only, as the reason).
    #[serde(skip)]
    confirm: Option<Confirm>,
    /// A line about the arm (e.g. "at the start pose", "2.4 cm from the start").
    pub arm: String,
    /// The e-stop, while it is latched: where it was pressed and how it is released. Nothing
    /// is chosen on the screen while it holds but the release (and pausing).
    #[serde(default)]
    pub stop: Option<String>,
    /// The last repeat or skip, which `u` undoes (until the next trial starts).
    #[serde(default)]
    pub undo: Option<Undo>,
    /// The pre-flight's checks, until the run's first trial starts.
    #[serde(default)]
    pub checklist: Option<Checklist>,
}

impl StudyScreen {
    pub fn new(schedule: Vec<ScheduledTrial>, status: Vec<TrialStatus>, blind: bool) -> Self {
        StudyScreen {
            schedule,
            status,
            blind,
            reason: None,
            confirm: None,
            arm: String::new(),
            stop: None,
            console: false,
            undo: None,
            checklist: None,
        }
    }

    /// Takes in the study screen as the session shows it (its trials, their progress, blind,
    /// the arm's line), keeping the skip reason being typed here: how a console follows it.
    pub fn follow(&mut self, shown: StudyScreen) {
        let reason = self.reason.take();
        let confirm = self.confirm.take();
        let console = self.console;
        *self = StudyScreen {
            reason,
            confirm,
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

    /// A pre-flight check failed: Start checks again, and only an override starts.
    pub fn checks_failed(&self) -> bool {
        self.checklist.as_ref().is_some_and(|c| !c.passed())
    }

    /// The question a repeat, a skip or an override waits on, naming the trial.
    pub fn question(&self) -> Option<String> {
        let name = |verb: &str, t: &ScheduledTrial| {
            format!("{verb} trial {}, {}, layout {}", t.number, t.task, t.layout)
        };
        match self.confirm.as_ref()? {
            Confirm::Repeat => self
                .last_settled()
                .map(|t| format!("{}? y/n", name("Repeat", t))),
            Confirm::Skip(reason) => self
                .next()
                .map(|t| format!("{} ({reason})? y/n", name("Skip", t))),
            Confirm::Override => {
                let failed: Vec<&str> = self
                    .checklist
                    .as_ref()
                    .map(|c| c.failed().into_iter().map(|i| i.name()).collect())
                    .unwrap_or_default();
                self.next().map(|t| {
                    format!(
                        "Start trial {} although {} failed? It is logged. y/n",
                        t.number,
                        failed.join(", ")
                    )
                })
            }
        }
    }

    /// What `u` undoes, in words.
    fn undo_line(&self) -> Option<String> {
        Some(match self.undo.as_ref()? {
            Undo::Repeat { trial } => {
                format!("u undo the repeat: trial {} counts as it was", trial.number)
            }
            Undo::Skip { trial } => format!("u undo the skip: trial {} is to run", trial.number),
        })
    }

    pub fn key(&mut self, key: KeyEvent) -> StudyChoice {
        let ctrl = key.modifiers.contains(KeyModifiers::CONTROL);
        // The stops first, as on every screen: Space only outside a typed reason.
        let stop = if self.typing() {
            keymap::is_text_free_stop(&key)
        } else {
            keymap::command(KeyScope::Main, &key) == Some(KeyCommand::EStop)
        };
        if stop {
            return StudyChoice::EStop;
        }
        if self.stop.is_some() {
            // A latched stop holds every choice but its release and pausing.
            self.confirm = None;
            return match keymap::command(self.scope(), &key) {
                _ if keymap::command(KeyScope::Main, &key) == Some(KeyCommand::ReleaseStop) => {
                    StudyChoice::ReleaseStop
                }
                Some(KeyCommand::Quit | KeyCommand::StudyPause) => StudyChoice::Pause,
                _ if ctrl && key.code == KeyCode::Char('c') => StudyChoice::Pause,
                _ => StudyChoice::Nothing,
            };
        }
        if let Some(confirm) = self.confirm.as_ref() {
            // Only y confirms; n or Esc cancels; any other key is ignored.
            return match key.code {
                KeyCode::Char('c') if ctrl => {
                    self.confirm = None;
                    StudyChoice::Pause
                }
                KeyCode::Char('y' | 'Y') => {
                    let choice = match confirm {
                        Confirm::Repeat => StudyChoice::RepeatLast,
                        Confirm::Skip(reason) => StudyChoice::Skip(reason.clone()),
                        Confirm::Override if self.next().is_some() => StudyChoice::Override,
                        Confirm::Override => StudyChoice::Nothing,
                    };
                    self.confirm = None;
                    choice
                }
                KeyCode::Char('n' | 'N') | KeyCode::Esc => {
                    self.confirm = None;
                    StudyChoice::Nothing
                }
                _ => StudyChoice::Nothing,
            };
        }
        if let Some(reason) = self.reason.as_mut() {
            match key.code {
                KeyCode::Enter if !reason.trim().is_empty() => {
                    let r = reason.trim().to_string();
                    self.reason = None;
                    self.confirm = Some(Confirm::Skip(r));
                    return StudyChoice::Nothing;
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
        // A deliberate key, then a confirmation.
        if key.code == KeyCode::Char('O') && self.checks_failed() && self.next().is_some() {
            self.confirm = Some(Confirm::Override);
            return StudyChoice::Nothing;
        }
        if ctrl && key.code == KeyCode::Char('c') {
            return StudyChoice::Pause;
        }
        // Offered, with its own line, only while there is something to undo.
        if key.code == KeyCode::Char('u') && self.undo.is_some() {
            return StudyChoice::Undo;
        }
        // The screen's keys are the keymap's (its hint lists them from there too); on a
        // console `q` closes the console (the console hears a pause as that).
        match keymap::command(self.scope(), &key) {
            Some(KeyCommand::Quit | KeyCommand::StudyPause) => StudyChoice::Pause,
            Some(KeyCommand::StudyStart) if self.next().is_some() => StudyChoice::Start,
            Some(KeyCommand::StudyRepeat) if self.last_settled().is_some() => {
                self.confirm = Some(Confirm::Repeat);
                StudyChoice::Nothing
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
        let checks = self
            .checklist
            .as_ref()
            .map_or(0, |c| c.checks.len() as u16 + 2);
        let h = area.height.min(20 + checks);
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
        if let Some(list) = &self.checklist {
            lines.push(Line::raw(""));
            lines.push(Line::styled("  pre-flight check", theme.accent()));
            for c in &list.checks {
                let (mark, style) = if c.ok {
                    ("✓", theme.ok())
                } else {
                    ("✗", theme.warning())
                };
                lines.push(Line::from(vec![
                    Span::styled(format!("  {mark} {:<9}", c.item.name()), style),
                    Span::raw(c.detail.clone()),
                ]));
            }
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
        if let Some(undo) = self.undo_line() {
            lines.push(Line::styled(format!("  {undo}"), theme.muted()));
        }
        if let Some(question) = self.question() {
            lines.push(Line::styled(format!("  {question}"), theme.warning()));
            lines.push(Line::styled("  y yes  n / Esc no", theme.muted()));
        } else {
            match &self.reason {
                Some(r) => {
                    lines.push(Line::styled("  Why skip it?", theme.accent()));
                    lines.push(Line::raw(format!("  {r}▏")));
                    lines.push(Line::styled("  Enter skip  Esc back", theme.muted()));
                }
                None if self.checks_failed() => {
                    lines.push(Line::styled(
                        "  A check failed: fix it, then Enter checks again and starts,",
                        theme.warning(),
                    ));
                    lines.push(Line::styled(
                        "  or O start anyway (logged) · s skip · h arm home (hold) · q pause",
                        theme.muted(),
                    ));
                }
                None => {
                    let hint = self.hint();
                    let keys: Vec<&str> = hint.split(" · ").collect();
                    // Broken between keys, never inside one, to the box's width.
                    for line in hint_lines(&keys, usize::from(w.saturating_sub(2))) {
                        lines.push(Line::styled(line, theme.muted()));
                    }
                }
            }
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

/// A key hint's items joined by " · ", indented two columns, on as few lines of `width`
/// columns as they fit: a line breaks between items, so no key is cut from its word (an item
/// wider than the line is on a line of its own, and wraps there).
pub fn hint_lines(items: &[&str], width: usize) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut line = String::new();
    for item in items {
        let next = if line.is_empty() {
            format!("  {item}")
        } else {
            format!("{line} · {item}")
        };
        if !line.is_empty() && next.chars().count() > width {
            out.push(std::mem::replace(&mut line, format!("  {item}")));
        } else {
            line = next;
        }
    }
    if !line.is_empty() {
        out.push(line);
    }
    out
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
        assert_eq!(s.key(key(KeyCode::Char('r'))), StudyChoice::Nothing);
        assert_eq!(s.key(key(KeyCode::Char('y'))), StudyChoice::RepeatLast);
        assert_eq!(s.key(key(KeyCode::Char('s'))), StudyChoice::Nothing);
        assert_eq!(
            s.key(key(KeyCode::Enter)),
            StudyChoice::Nothing,
            "a reason is needed"
        );
        for c in "arm fault".chars() {
            s.key(key(KeyCode::Char(c)));
        }
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::Nothing);
        assert_eq!(
            s.key(key(KeyCode::Char('y'))),
            StudyChoice::Skip("arm fault".into())
        );
        assert_eq!(s.key(key(KeyCode::Char('q'))), StudyChoice::Pause);
        assert_eq!(s.key(key(KeyCode::Char('h'))), StudyChoice::Home(true));
    }

    fn two_done() -> StudyScreen {
        screen(|i| {
            if i < 2 {
                TrialStatus::Done { file: "x".into() }
            } else {
                TrialStatus::Pending
            }
        })
    }

    #[test]
    fn repeat_and_skip_ask_first_naming_the_trial_and_only_y_confirms() {
        let mut s = two_done();
        // Repeat: the question names the last settled trial; y confirms.
        assert_eq!(s.key(key(KeyCode::Char('r'))), StudyChoice::Nothing);
        assert_eq!(
            s.question().as_deref(),
            Some("Repeat trial 2, water-pouring, layout 0? y/n")
        );
        let shown = text(&s, 120, 40);
        assert!(
            shown.contains("Repeat trial 2, water-pouring, layout 0? y/n"),
            "{shown}"
        );
        assert_eq!(s.key(key(KeyCode::Char('y'))), StudyChoice::RepeatLast);
        assert_eq!(s.question(), None);
        // Skip: the reason, then the question names the next trial with it.
        s.key(key(KeyCode::Char('s')));
        for c in "arm fault".chars() {
            s.key(key(KeyCode::Char(c)));
        }
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::Nothing);
        assert_eq!(
            s.question().as_deref(),
            Some("Skip trial 3, water-pouring, layout 0 (arm fault)? y/n")
        );
        assert_eq!(
            s.key(key(KeyCode::Char('y'))),
            StudyChoice::Skip("arm fault".into())
        );
    }

    #[test]
    fn n_or_esc_cancels_a_repeat_or_skip() {
        let mut s = two_done();
        s.key(key(KeyCode::Char('r')));
        assert_eq!(s.key(key(KeyCode::Char('n'))), StudyChoice::Nothing);
        assert_eq!(s.question(), None);
        assert!(!text(&s, 120, 40).contains("y/n"));
        s.key(key(KeyCode::Char('s')));
        s.key(key(KeyCode::Char('x')));
        s.key(key(KeyCode::Enter));
        assert!(s.question().is_some());
        assert_eq!(s.key(key(KeyCode::Esc)), StudyChoice::Nothing);
        assert_eq!(s.question(), None);
        assert!(!s.typing(), "the reason is dropped too");
        // Back on the screen: Enter starts as before.
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::Start);
    }

    #[test]
    fn a_key_pressed_by_mistake_while_asked_does_nothing() {
        let mut s = two_done();
        // The experimenter ends a trial with t and presses r for the rule editor, then more.
        s.key(key(KeyCode::Char('r')));
        for k in [
            KeyCode::Char('r'),
            KeyCode::Enter,
            KeyCode::Char('s'),
            KeyCode::Char('t'),
            KeyCode::Char('q'),
            KeyCode::Char('u'),
        ] {
            assert_eq!(s.key(key(k)), StudyChoice::Nothing, "{k:?}");
        }
        assert!(s.question().is_some(), "still asking");
        // The e-stop is the e-stop while a question waits too.
        assert_eq!(s.key(key(KeyCode::Char(' '))), StudyChoice::EStop);
        assert!(s.question().is_some(), "and the question still waits");
        assert_eq!(s.key(key(KeyCode::Char('n'))), StudyChoice::Nothing);
    }

    #[test]
    fn u_undoes_the_last_repeat_or_skip_only_when_there_is_one() {
        let mut s = two_done();
        assert_eq!(s.key(key(KeyCode::Char('u'))), StudyChoice::Nothing);
        let t = s.next().unwrap().clone();
        s.undo = Some(Undo::Repeat { trial: t.clone() });
        let shown = text(&s, 120, 40);
        assert!(
            shown.contains("u undo the repeat: trial 3 counts as it was"),
            "{shown}"
        );
        assert_eq!(s.key(key(KeyCode::Char('u'))), StudyChoice::Undo);
        s.undo = Some(Undo::Skip { trial: t });
        assert!(text(&s, 120, 40).contains("u undo the skip: trial 3 is to run"));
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
    fn the_key_hint_breaks_between_keys() {
        let keys = ["Enter start", "r repeat last", "q pause"];
        assert_eq!(
            hint_lines(&keys, 80),
            ["  Enter start · r repeat last · q pause"]
        );
        assert_eq!(
            hint_lines(&keys, 30),
            ["  Enter start · r repeat last", "  q pause"]
        );
        assert_eq!(hint_lines(&keys, 3).len(), 3);
        assert!(hint_lines(&[], 10).is_empty());
    }

    #[test]
    fn a_finished_study_offers_no_start() {
        let mut s = screen(|_| TrialStatus::Done { file: "x".into() });
        assert!(s.next().is_none());
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::Nothing);
        assert!(text(&s, 80, 24).contains("The study is complete"));
    }

    #[test]
    fn a_failed_check_is_shown_and_only_a_confirmed_override_starts_anyway() {
        use crate::study::preflight::{self, ArmReading, Checklist};
        let mut s = screen(|_| TrialStatus::Pending);
        // No override while nothing failed.
        s.checklist = Some(Checklist::new(vec![preflight::arm(&ArmReading::Simulated)]));
        s.key(KeyEvent::new(KeyCode::Char('O'), KeyModifiers::SHIFT));
        assert_eq!(s.key(key(KeyCode::Char('y'))), StudyChoice::Nothing);
        s.checklist = Some(Checklist::new(vec![
            preflight::arm(&ArmReading::Simulated),
            preflight::no_llm("no API key"),
        ]));
        let shown = text(&s, 80, 30);
        assert!(shown.contains("pre-flight check"), "{shown}");
        assert!(shown.contains("✗ LLM"), "{shown}");
        assert!(shown.contains("O start anyway (logged)"), "{shown}");
        // Enter is still Start: the workflow checks again before it starts anything.
        assert_eq!(s.key(key(KeyCode::Enter)), StudyChoice::Start);
        let shift_o = KeyEvent::new(KeyCode::Char('O'), KeyModifiers::SHIFT);
        assert_eq!(s.key(shift_o), StudyChoice::Nothing);
        assert!(text(&s, 80, 30).contains("Start trial 1 although LLM failed?"));
        assert_eq!(s.key(key(KeyCode::Char('n'))), StudyChoice::Nothing);
        assert_eq!(
            s.key(key(KeyCode::Char('y'))),
            StudyChoice::Nothing,
            "asked again"
        );
        s.key(shift_o);
        assert_eq!(s.key(key(KeyCode::Char('y'))), StudyChoice::Override);
    }
}
