//! The whole screen as a pure function of a `View`: picks the full, compact or too-small layout
//! by terminal size and draws every panel, then the help overlay on top.
//!
//! It runs up to 30 times a second over SSH, so it only lays out and formats; there is no
//! state between frames and no clock but `view.now`.

use ratatui::Frame;
use ratatui::layout::{Alignment, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, BorderType, Paragraph, Wrap};

use crate::core::Initiator;
use crate::tui::theme::Theme;
use crate::tui::view::{LinkStatus, MotionState, PredictorView, View};
use crate::tui::{help, mode_map};

/// Smallest terminal the compact layout fits in.
pub const MIN_SIZE: (u16, u16) = (40, 12);
/// Smallest terminal the full layout fits in.
pub const FULL_SIZE: (u16, u16) = (80, 24);

/// Draws `view` on the whole frame.
pub fn render(view: &View, theme: &Theme, frame: &mut Frame) {
    let area = frame.area();
    if area.is_empty() {
        return;
    }
    frame.buffer_mut().set_style(area, theme.base());
    if area.width < MIN_SIZE.0 || area.height < MIN_SIZE.1 {
        too_small(view, theme, frame, area);
        return;
    }
    if area.width >= FULL_SIZE.0 && area.height >= FULL_SIZE.1 {
        full(view, theme, frame, area);
    } else {
        compact(view, theme, frame, area);
    }
    if view.help {
        help::render(theme, frame, area);
    }
}

fn full(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    let mut rest = area;
    let header_row = take_top(&mut rest, 1);
    let message_row = take_bottom(&mut rest, 1);
    let status_row = take_bottom(&mut rest, 1);
    // A fixed share, not one row per rule, so the mode map does not move when a rule is
    // learned mid-trial.
    let rules_h = share(rest.height, 30).clamp(3, 14);
    let rules_area = take_bottom(&mut rest, rules_h);
    let side_w = share(area.width, 35).clamp(28, 44);
    let side = take_right(&mut rest, side_w);
    let map_area = rest;

    render_header(view, theme, frame, header_row);

    let mut map_block = match stop_banner(view.motion, theme) {
        Some((text, style)) => Block::bordered()
            .border_type(BorderType::Thick)
            .border_style(if view.motion == MotionState::EStop {
                theme.error()
            } else {
                theme.warning()
            })
            .title(Line::styled(format!(" {text} "), style)),
        None => Block::bordered()
            .border_style(theme.border())
            .title(Line::styled(" Mode ", theme.accent())),
    };
    if view.success {
        map_block =
            map_block.title_bottom(Line::styled(" ✓ task complete ", theme.ok()).centered());
    }
    let map_inner = map_block.inner(map_area);
    frame.render_widget(map_block, map_area);
    mode_map::render(view, theme, frame, map_inner);

    let mut side = side;
    let counter = take_top(&mut side, 5);
    render_counter(view, theme, frame, counter);
    let held = take_top(&mut side, 3);
    render_held(view, theme, frame, held);
    let arm = take_top(&mut side, 6);
    render_arm(view, theme, frame, arm);
    if side.height >= 7 {
        render_legend(theme, frame, side);
    }

    // A wide experimenter's terminal has room for a top-down sketch beside the rules.
    let mut rules_area = rules_area;
    if area.width >= 110 && rules_area.height >= 6 && !view.objects.is_empty() {
        let sketch = take_right(&mut rules_area, side_w);
        render_sketch(view, theme, frame, sketch);
    }
    render_rules(view, theme, frame, rules_area);
    frame.render_widget(Paragraph::new(status_line(view, theme, false)), status_row);
    render_message(view, theme, frame, message_row);
}

fn compact(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    let mut rest = area;
    let header_row = take_top(&mut rest, 1);
    // The message is the first thing to go when rows are short. Its row is kept even when
    // there is no message, so the mode map does not jump as messages come and go.
    let message_row = if area.height >= 16 {
        take_bottom(&mut rest, 1)
    } else {
        Rect::default()
    };
    let status_row = take_bottom(&mut rest, 1);
    let counter_row = take_bottom(&mut rest, 1);

    match stop_banner(view.motion, theme) {
        Some((text, style)) => frame.render_widget(
            Paragraph::new(Line::styled(text, style))
                .style(style)
                .alignment(Alignment::Center),
            header_row,
        ),
        None => {
            let trial = view
                .trial
                .map_or_else(|| "no trial".to_owned(), |t| format!("T{t}"));
            let left = Line::from(vec![
                Span::styled(view.task.as_str(), theme.accent()),
                Span::styled(" · ", theme.muted()),
                Span::raw(format!("L{} · {trial} · {}", view.layout, view.method)),
            ]);
            render_with_hint(
                frame,
                header_row,
                left,
                Line::styled("? help", theme.muted()),
            );
        }
    }
    mode_map::render(view, theme, frame, rest);

    let mut counter = vec![
        Span::styled("Switches ", theme.muted()),
        Span::styled(view.switches.to_string(), theme.accent()),
        Span::styled(" │ ", theme.muted()),
    ];
    counter.extend(held_spans(view, theme));
    frame.render_widget(Paragraph::new(Line::from(counter)), counter_row);
    frame.render_widget(Paragraph::new(status_line(view, theme, true)), status_row);
    render_message(view, theme, frame, message_row);
}

fn render_message(view: &View, theme: &Theme, frame: &mut Frame, row: Rect) {
    if let Some(message) = &view.message {
        frame.render_widget(
            Paragraph::new(Line::from(vec![
                Span::styled("› ", theme.muted()),
                Span::raw(message.as_str()),
            ])),
            row,
        );
    }
}

fn too_small(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    let need = format!("need {}×{}", MIN_SIZE.0, MIN_SIZE.1);
    let now = Line::styled(format!("now {}×{}", area.width, area.height), theme.muted());
    // Short lines on tiny screens, so the size needed is still readable unwrapped.
    let mut lines = if area.width >= 32 {
        vec![
            Line::styled(format!("terminal too small ({need})"), theme.warning()),
            now,
        ]
    } else {
        vec![
            Line::styled("too small", theme.warning()),
            Line::styled(need, theme.warning()),
            now,
        ]
    };
    // A stopped arm matters more than the size hint: it goes first.
    if let Some((long, short)) = stop_texts(view.motion) {
        let text = if area.width >= 32 { long } else { short };
        lines.insert(0, Line::styled(text, stop_style(view.motion, theme)));
    }
    let rows = lines.len() as u16;
    let mut body = area;
    take_top(&mut body, area.height.saturating_sub(rows) / 2);
    frame.render_widget(
        Paragraph::new(lines)
            .alignment(Alignment::Center)
            .wrap(Wrap { trim: true }),
        body,
    );
}

fn render_header(view: &View, theme: &Theme, frame: &mut Frame, row: Rect) {
    let sep = || Span::styled(" │ ", theme.muted());
    let trial = view
        .trial
        .map_or_else(|| "no trial".to_owned(), |t| format!("trial {t}"));
    let left = Line::from(vec![
        Span::styled(" lams", theme.muted()),
        sep(),
        Span::styled(view.task.as_str(), theme.accent()),
        sep(),
        Span::raw(format!("layout {}", view.layout)),
        sep(),
        Span::raw(trial),
        sep(),
        Span::raw("method "),
        Span::styled(
            view.method.as_str(),
            Style::new().add_modifier(Modifier::BOLD),
        ),
    ]);
    let hint = Line::styled("? help  q quit ", theme.muted());
    render_with_hint(frame, row, left, hint);
}

/// `left` on the row, and `hint` right-aligned only if both fit with a space between.
fn render_with_hint(frame: &mut Frame, row: Rect, left: Line, hint: Line) {
    let fits = left.width() + hint.width() < usize::from(row.width);
    frame.render_widget(Paragraph::new(left), row);
    if fits {
        frame.render_widget(Paragraph::new(hint).alignment(Alignment::Right), row);
    }
}

/// The text and style of a stop worth shouting about, if the arm is in one.
fn stop_banner(motion: MotionState, theme: &Theme) -> Option<(&'static str, Style)> {
    stop_texts(motion).map(|(long, _)| (long, stop_style(motion, theme)))
}

/// Long and short texts of a stop: the short one goes where the long one is already shown.
fn stop_texts(motion: MotionState) -> Option<(&'static str, &'static str)> {
    match motion {
        MotionState::Moving | MotionState::Idle => None,
        MotionState::Watchdog => Some(("■ STOPPED: no fresh input (watchdog)", "■ STOPPED")),
        MotionState::InputLost => Some(("■ STOPPED: input device lost", "■ STOPPED")),
        MotionState::EStop => Some(("■ E-STOP — Enter releases", "■ E-STOP")),
    }
}

fn stop_style(motion: MotionState, theme: &Theme) -> Style {
    if motion == MotionState::EStop {
        theme.error_badge()
    } else {
        theme.warning_badge()
    }
}

fn status_line<'a>(view: &'a View, theme: &Theme, compact: bool) -> Line<'a> {
    let sep = || Span::styled(" │ ", theme.muted());
    let badge = stop_texts(view.motion).map(|(long, short)| if compact { short } else { long });
    let mut spans = vec![match badge {
        Some(text) => Span::styled(format!(" {text} "), stop_style(view.motion, theme)),
        None if view.motion == MotionState::Moving => Span::styled(" ● moving ", theme.ok()),
        None => Span::styled(" ○ idle ", theme.muted()),
    }];
    spans.push(Span::styled("│ ", theme.muted()));
    if !compact {
        spans.push(Span::raw(view.arm.as_str()));
        spans.push(Span::styled(": ", theme.muted()));
    }
    spans.push(match &view.link {
        LinkStatus::Connected => Span::styled("connected", theme.ok()),
        LinkStatus::Connecting => Span::styled("connecting…", theme.warning()),
        LinkStatus::Lost(reason) => Span::styled(format!("link lost: {reason}"), theme.error()),
    });
    // The full layout shows success on the mode map instead.
    if view.success && compact {
        spans.push(sep());
        spans.push(Span::styled("✓ task complete", theme.ok()));
    }
    if !compact {
        spans.push(sep());
        if view.inputs.is_empty() {
            spans.push(Span::styled("no input device", theme.warning()));
        } else {
            spans.push(Span::styled("input ", theme.muted()));
            spans.push(Span::raw(view.inputs.join(", ")));
        }
    }
    if let Some(p) = &view.predictor {
        spans.push(sep());
        spans.push(predictor_span(view, p, theme, compact));
    }
    if let Some(first) = view.faults.first() {
        spans.push(sep());
        let more = if view.faults.len() > 1 {
            format!(" (+{})", view.faults.len() - 1)
        } else {
            String::new()
        };
        let text = if compact {
            format!("FAULT{more}")
        } else {
            format!("FAULT: {first}{more} — Enter clears")
        };
        spans.push(Span::styled(text, theme.error_badge()));
    }
    Line::from(spans)
}

/// The LLM predictor's state: asking (and for how long), the last failure, or the last
/// answer's latency.
fn predictor_span<'a>(view: &View, p: &PredictorView, theme: &Theme, compact: bool) -> Span<'a> {
    if let Some(since) = p.querying_since {
        let secs = view.now.saturating_sub(since).as_secs_f64();
        return Span::styled(format!("LLM asking {secs:.1} s"), theme.warning());
    }
    if p.endpoint.starts_with("offline") {
        let text = if compact {
            "LLM offline".to_string()
        } else {
            format!("LLM {}", p.endpoint)
        };
        return Span::styled(text, theme.warning());
    }
    if let Some(e) = &p.last_error {
        let text = if compact {
            "LLM error".to_string()
        } else {
            format!("LLM error: {e}")
        };
        return Span::styled(text, theme.error());
    }
    match p.last_latency {
        Some(l) if compact => Span::styled(format!("LLM {} ms", l.as_millis()), theme.muted()),
        Some(l) => Span::styled(
            format!("LLM {} ms ({})", l.as_millis(), p.endpoint),
            theme.muted(),
        ),
        None if compact => Span::styled("LLM ready", theme.muted()),
        None => Span::styled(format!("LLM {}", p.endpoint), theme.muted()),
    }
}

fn render_counter(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    let block = panel(" Switches ", theme);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let text = view.switches.to_string();
    // Three-row digits, readable from the participant's seat; plain text if they don't fit.
    let big_w = text.len() * 4;
    let lines = if inner.height >= 3 && big_w <= usize::from(inner.width) {
        (0..3)
            .map(|row| {
                let glyphs: Vec<&str> = text
                    .bytes()
                    .map(|b| BIG_DIGITS[usize::from(b.saturating_sub(b'0')).min(9)][row])
                    .collect();
                Line::styled(glyphs.join(" "), theme.accent())
            })
            .collect()
    } else {
        vec![Line::styled(text, theme.accent())]
    };
    let pad = inner.height.saturating_sub(lines.len() as u16) / 2;
    let mut body = inner;
    take_top(&mut body, pad);
    frame.render_widget(Paragraph::new(lines).alignment(Alignment::Center), body);
}

const BIG_DIGITS: [[&str; 3]; 10] = [
    ["┏━┓", "┃ ┃", "┗━┛"],
    [" ┓ ", " ┃ ", " ┻ "],
    ["╺━┓", "┏━┛", "┗━╸"],
    ["╺━┓", " ━┫", "╺━┛"],
    ["╻ ╻", "┗━┫", "  ╹"],
    ["┏━╸", "┗━┓", "╺━┛"],
    ["┏━╸", "┣━┓", "┗━┛"],
    ["╺━┓", "  ┃", "  ╹"],
    ["┏━┓", "┣━┫", "┗━┛"],
    ["┏━┓", "┗━┫", "╺━┛"],
];

fn held_spans<'a>(view: &'a View, theme: &Theme) -> Vec<Span<'a>> {
    match &view.held {
        Some(object) => vec![
            Span::styled("holding ", theme.muted()),
            Span::styled(object.as_str(), Style::new().add_modifier(Modifier::BOLD)),
        ],
        None => vec![Span::styled("nothing held", theme.muted())],
    }
}

fn render_held(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    let block = panel(" Holding ", theme);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let line = match &view.held {
        Some(object) => Line::styled(object.as_str(), Style::new().add_modifier(Modifier::BOLD)),
        None => Line::styled("nothing held", theme.muted()),
    };
    frame.render_widget(Paragraph::new(line).alignment(Alignment::Center), inner);
}

fn render_arm(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    let block = panel(" Arm pose ", theme);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let p = view.pose;
    let axis = |name: &'static str, cm: f64, angle: &'static str, deg: f64| {
        Line::from(vec![
            Span::styled(name, theme.muted()),
            Span::raw(format!("{cm:>7.1}")),
            Span::styled(" cm   ", theme.muted()),
            Span::styled(angle, theme.muted()),
            Span::raw(format!("{deg:>7.1}")),
            Span::styled("°", theme.muted()),
        ])
    };
    let g = view.gripper;
    let closed = g >= 0.5;
    let percent = (g.clamp(0.0, 1.0) * 100.0).round();
    let lines = vec![
        axis("x", p[0], "θx", p[3]),
        axis("y", p[1], "θy", p[4]),
        axis("z", p[2], "θz", p[5]),
        Line::from(vec![
            Span::styled("gripper ", theme.muted()),
            Span::styled(
                if closed { "closed" } else { "open" },
                Style::new().add_modifier(Modifier::BOLD),
            ),
            // NaN clamps to NaN and prints as such: a broken reading stays visible.
            Span::raw(format!(" ({percent:.0}%)")),
        ]),
    ];
    frame.render_widget(Paragraph::new(lines), inner);
}

/// The table seen from above, for the experimenter: forward is up, left is left; objects by
/// their initials, the gripper as a cross with a stroke the way it points.
fn render_sketch(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    use ratatui::widgets::canvas::{Canvas, Line as CanvasLine};
    let finite = |v: f64| {
        if v.is_finite() {
            v.clamp(-1e4, 1e4)
        } else {
            0.0
        }
    };
    let (ex, ey) = (finite(view.pose[0]), finite(view.pose[1]));
    // Bounds that hold the study's tables and everything on screen, with a margin.
    let xs = view
        .objects
        .iter()
        .map(|o| finite(o.x))
        .chain([ex, 15.0, 95.0]);
    let ys = view
        .objects
        .iter()
        .map(|o| finite(o.y))
        .chain([ey, -20.0, 60.0]);
    let (x0, x1) = xs.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let (y0, y1) = ys.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let held = theme.highlight(crate::core::Initiator::Manual);
    let pointer = theme.accent().fg.unwrap_or_default();
    let canvas = Canvas::default()
        .block(panel(" Top view ", theme))
        // Screen x is the base frame's -y (left is left), screen y its x (forward is up).
        .x_bounds([-(y1 + 5.0), -(y0 - 5.0)])
        .y_bounds([x0 - 5.0, x1 + 5.0])
        .paint(move |ctx| {
            let [hx, hy] = view.heading.map(finite);
            ctx.draw(&CanvasLine {
                x1: -ey,
                y1: ex,
                x2: -ey - hy * 15.0,
                y2: ex + hx * 15.0,
                color: pointer,
            });
            ctx.print(-ey, ex, Line::styled("+", theme.accent()));
            for o in &view.objects {
                let style = if o.held { held } else { theme.base() };
                let initials: String = o
                    .name
                    .split_whitespace()
                    .filter_map(|w| w.chars().next())
                    .collect::<String>()
                    .to_uppercase();
                ctx.print(-finite(o.y), finite(o.x), Line::styled(initials, style));
            }
        });
    frame.render_widget(canvas, area);
}

fn render_legend(theme: &Theme, frame: &mut Frame, area: Rect) {
    let block = panel(" Legend ", theme);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let sample = |who: Initiator, text: &'static str| {
        Line::from(vec![
            Span::styled(" ▲ ", theme.highlight(who)),
            Span::raw(" "),
            Span::raw(text),
        ])
    };
    let lines = vec![
        sample(Initiator::Llm, "changed by the LLM or heuristic"),
        sample(Initiator::SecondChoice, "the LLM's second choice"),
        sample(Initiator::Manual, "changed by you"),
        Line::from(vec![
            Span::styled("  •  ", theme.accent()),
            Span::raw("changed, counted at next move"),
        ]),
        Line::from(vec![
            Span::styled(" ┏━┓ ", theme.accent()),
            Span::raw("stick pushed that way"),
        ]),
    ];
    frame.render_widget(Paragraph::new(lines), inner);
}

fn render_rules(view: &View, theme: &Theme, frame: &mut Frame, area: Rect) {
    let title = if view.rules.is_empty() {
        " Rules ".to_owned()
    } else {
        format!(" Rules ({}) ", view.rules.len())
    };
    let block = panel(&title, theme);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    if view.rules.is_empty() {
        frame.render_widget(
            Paragraph::new(Line::styled("No rules learned yet", theme.muted())),
            inner,
        );
        return;
    }
    let rows = usize::from(inner.height);
    let width = usize::from(inner.width);
    let number_w = view.rules.len().to_string().len();
    let room = width.saturating_sub(number_w + 2);
    // Every rule gets a row before any gets a second; when they don't all fit, the last row
    // says how many are hidden.
    let shown = if view.rules.len() > rows {
        rows.saturating_sub(1)
    } else {
        view.rules.len()
    };
    let hidden_row = usize::from(shown < view.rules.len());
    let mut spare = rows.saturating_sub(shown + hidden_row);
    let mut lines: Vec<Line> = Vec::with_capacity(rows);
    for (i, rule) in view.rules.iter().take(shown).enumerate() {
        let wrapped = wrap(rule, room);
        let extra = wrapped.len().saturating_sub(1).min(spare);
        spare -= extra;
        let last = extra;
        for (j, part) in wrapped.iter().take(extra + 1).enumerate() {
            let lead = if j == 0 {
                Span::styled(format!("{:>number_w$}. ", i + 1), theme.accent())
            } else {
                Span::raw(" ".repeat(number_w + 2))
            };
            // The rule's last visible row is cut with "…" if its text goes on.
            let text = if j == last && wrapped.len() > last + 1 {
                ellipsize(&format!("{part} {}", wrapped[last + 1]), room)
            } else {
                part.clone()
            };
            lines.push(Line::from(vec![lead, Span::raw(text)]));
        }
    }
    if shown < view.rules.len() {
        lines.push(Line::styled(
            format!("… {} more", view.rules.len() - shown),
            theme.muted(),
        ));
    }
    frame.render_widget(Paragraph::new(lines), inner);
}

/// `text` broken at spaces into rows of at most `room` characters; a word longer than a row
/// is split.
pub(crate) fn wrap(text: &str, room: usize) -> Vec<String> {
    let room = room.max(1);
    let mut rows = vec![];
    let mut row = String::new();
    let mut row_len = 0;
    for word in text.split_whitespace() {
        let mut word: Vec<char> = word.chars().collect();
        while word.len() > room {
            if row_len > 0 {
                rows.push(std::mem::take(&mut row));
                row_len = 0;
            }
            rows.push(word.drain(..room).collect());
        }
        if word.is_empty() {
            continue;
        }
        let gap = usize::from(row_len > 0);
        if row_len + gap + word.len() > room {
            rows.push(std::mem::take(&mut row));
            row_len = 0;
        } else if gap == 1 {
            row.push(' ');
            row_len += 1;
        }
        row_len += word.len();
        row.extend(word);
    }
    if row_len > 0 || rows.is_empty() {
        rows.push(row);
    }
    rows
}

fn panel<'a>(title: &str, theme: &Theme) -> Block<'a> {
    Block::bordered()
        .border_style(theme.border())
        .title(Line::styled(title.to_owned(), theme.accent()))
}

/// `text` cut to `room` characters, ending in "…" when cut.
pub(crate) fn ellipsize(text: &str, room: usize) -> String {
    if text.chars().count() <= room {
        return text.to_owned();
    }
    let mut out: String = text.chars().take(room.saturating_sub(1)).collect();
    if room > 0 {
        out.push('…');
    }
    out
}

/// `percent` of `cells`, without the overflow `cells * percent` has on a huge terminal.
fn share(cells: u16, percent: u32) -> u16 {
    u16::try_from(u32::from(cells) * percent / 100).unwrap_or(u16::MAX)
}

fn take_top(rect: &mut Rect, rows: u16) -> Rect {
    let rows = rows.min(rect.height);
    let top = Rect::new(rect.x, rect.y, rect.width, rows);
    rect.y = rect.y.saturating_add(rows);
    rect.height -= rows;
    top
}

fn take_bottom(rect: &mut Rect, rows: u16) -> Rect {
    let rows = rows.min(rect.height);
    rect.height -= rows;
    Rect::new(rect.x, rect.y.saturating_add(rect.height), rect.width, rows)
}

fn take_right(rect: &mut Rect, cols: u16) -> Rect {
    let cols = cols.min(rect.width);
    rect.width -= cols;
    Rect::new(rect.x.saturating_add(rect.width), rect.y, cols, rect.height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsize_cuts_at_room_and_marks_it() {
        assert_eq!(ellipsize("Move up", 10), "Move up");
        assert_eq!(ellipsize("Move up", 7), "Move up");
        assert_eq!(ellipsize("Move up", 5), "Move…");
        assert_eq!(ellipsize("Move up", 1), "…");
        assert_eq!(ellipsize("Move up", 0), "");
    }

    #[test]
    fn wrap_breaks_at_spaces_and_splits_long_words() {
        assert_eq!(wrap("Move up to lift", 7), ["Move up", "to lift"]);
        assert_eq!(wrap("abcdefghij x", 4), ["abcd", "efgh", "ij x"]);
        assert_eq!(wrap("", 5), [""]);
        assert_eq!(wrap("a  b", 0), ["a", "b"]);
    }

    #[test]
    fn taking_rows_never_exceeds_the_rect() {
        let mut r = Rect::new(2, 3, 10, 4);
        assert_eq!(take_top(&mut r, 9), Rect::new(2, 3, 10, 4));
        assert_eq!(r.height, 0);
        let mut r = Rect::new(2, 3, 10, 4);
        assert_eq!(take_bottom(&mut r, 1), Rect::new(2, 6, 10, 1));
        assert_eq!(take_right(&mut r, 99), Rect::new(2, 3, 10, 3));
        assert_eq!(r.width, 0);
    }
}
