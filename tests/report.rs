//! `lams report` from the fixture logs: the table's numbers, the CSV read back, the figure's bars
//! in SVG and PNG, crashed and foreign logs, and the statistics against hand-computed values.
//!
//! The fixtures (`tests/fixtures/logs`): participants P01–P03; water-pouring with lams,
//! static-llm and grouped, book-storage with lams and static-llm; trials 1–3. In a trial with
//! s switches, switch k starts with a `stop` at 5000k − 2500 ms; the task completes at
//! 5000(s + 1) + 500 ms after a `trial-start` at 500 ms, so the task time is 5(s + 1) s. An LLM
//! method predicts 1.5 s after the stop and the user corrects 2.2 s and moves 2.8 s after it
//! (2.8 s switching per switch); grouped presses X 0.5 s after the stop (0.5 s each). lams
//! makes 1 + 2s calls (a mode call per pause and a rules call per correction, 100 and 250
//! tokens), static-llm 1 + s. Book-storage static-llm P03 trial 3 crashed after its 9th switch
//! (torn last line, no trial-end; last event at 45 300 ms). `misc/not-a-log.jsonl` is not a log.

use lams::report::figure::{Role, Shape};
use lams::report::stats::PMethod;
use lams::report::{
    FontSource, ReportOptions, StudyTable, erfc, holm, layout_figure, pairwise_tests, parse_log,
    read_log, read_logs, render_csv, render_markdown, render_png, render_svg, report, wilcoxon,
};
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/logs")
}

fn table() -> StudyTable {
    let trials = read_logs(&fixtures()).unwrap().trials;
    StudyTable::aggregate(&trials)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9 * b.abs().max(1.0)
}

#[test]
fn the_fixture_folder_gives_the_known_table() {
    let read = read_logs(&fixtures()).unwrap();
    let (trials, skipped, warnings) = (read.trials, read.skipped, read.warnings);
    assert_eq!(trials.len(), 45);
    assert_eq!(skipped, 1, "{warnings:?}");
    let table = StudyTable::aggregate(&trials);
    assert_eq!(table.rows.len(), 15);
    assert_eq!(table.tasks(), ["book-storage", "water-pouring"]);
    assert_eq!(table.methods(), ["lams", "static-llm", "grouped"]);

    let r = table.row("water-pouring", "lams", 1).unwrap();
    assert_eq!(r.manual_switches.n, 3);
    assert!(close(r.manual_switches.mean, 7.0));
    assert!(close(r.manual_switches.sd.unwrap(), 1.0));
    assert!(close(r.task_time_s.mean, 40.0));
    assert!(close(r.task_time_s.sd.unwrap(), 5.0));
    assert_eq!(r.not_completed, 0);
    assert!(close(r.switching_s.mean, 19.6));
    assert!(close(r.switching_s.sd.unwrap(), 2.8));
    assert!(close(r.llm_calls.mean, 15.0));
    assert!(close(r.llm_calls.sd.unwrap(), 2.0));
    assert!(close(r.tokens.mean, 2550.0));
    assert!(close(r.tokens.sd.unwrap(), 350.0));

    let r = table.row("water-pouring", "lams", 3).unwrap();
    assert!(close(r.manual_switches.mean, 4.0));

    let r = table.row("water-pouring", "grouped", 1).unwrap();
    assert!(close(r.manual_switches.mean, 13.0));
    assert!(close(r.switching_s.mean, 6.5));
    assert!(close(r.switching_s.sd.unwrap(), 0.5));
    assert!(close(r.task_time_s.mean, 70.0));
    assert!(close(r.llm_calls.mean, 0.0));
    assert!(close(r.tokens.mean, 0.0));

    let r = table.row("water-pouring", "static-llm", 1).unwrap();
    assert!(close(r.manual_switches.mean, 9.0));
    assert!(close(r.llm_calls.mean, 10.0));
    assert!(close(r.tokens.mean, 1000.0));
    assert!(close(r.tokens.sd.unwrap(), 100.0));

    // The crashed trial: 9 switches from the last manual-switches total, time to its last event.
    let r = table.row("book-storage", "static-llm", 3).unwrap();
    assert_eq!(r.participants, ["P01", "P02", "P03"]);
    assert!(close(r.manual_switches.mean, 8.0));
    assert_eq!(r.not_completed, 1);
    // 45, 40 and 44.8 s.
    assert!(close(r.task_time_s.mean, (45.0 + 40.0 + 44.8) / 3.0));
    assert!((r.task_time_s.sd.unwrap() - 2.830783).abs() < 1e-6);
    assert!(close(r.switching_s.mean, 22.4));
    assert!(table.row("book-storage", "grouped", 1).is_none());
}

#[test]
fn the_markdown_table_is_as_reviewed() {
    insta::assert_snapshot!(render_markdown(&table()));
}

#[test]
fn the_csv_parses_back_to_the_table() {
    let table = table();
    let csv = render_csv(&table);
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 15);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), table.rows.len());
    for (fields, row) in rows.iter().zip(&table.rows) {
        assert_eq!(fields.len(), header.len());
        assert_eq!(fields[col("task")], row.task);
        assert_eq!(fields[col("method")], row.method);
        assert_eq!(fields[col("trial")].parse::<u64>().unwrap(), row.trial);
        assert_eq!(
            fields[col("n")].parse::<usize>().unwrap(),
            row.manual_switches.n
        );
        let number = |name: &str| fields[col(name)].parse::<f64>().unwrap();
        assert!((number("manual_switches_mean") - row.manual_switches.mean).abs() < 1e-4);
        assert!((number("manual_switches_sd") - row.manual_switches.sd.unwrap()).abs() < 1e-4);
        assert!((number("task_time_s_mean") - row.task_time_s.mean).abs() < 1e-4);
        assert!((number("switching_s_mean") - row.switching_s.mean).abs() < 1e-4);
        assert!((number("tokens_mean") - row.tokens.mean).abs() < 1e-4);
        assert_eq!(
            fields[col("not_completed")].parse::<usize>().unwrap(),
            row.not_completed
        );
    }
}

#[test]
fn the_svg_has_one_bar_per_method_and_trial() {
    let table = table();
    let figure = layout_figure(&table, 960, 480);
    let svg = render_svg(&figure);
    assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
    assert!(svg.trim_end().ends_with("</svg>"));
    // water-pouring: 3 methods × 3 trials; book-storage: 2 × 3.
    assert_eq!(svg.matches("<rect class=\"bar\"").count(), 15);
    assert_eq!(svg.matches("<rect class=\"legend-swatch\"").count(), 3);
    // Each bar names its task, method and trial; one of each.
    for (task, methods) in [
        ("water-pouring", &["lams", "static-llm", "grouped"][..]),
        ("book-storage", &["lams", "static-llm"][..]),
    ] {
        for method in methods {
            for trial in 1..=3 {
                let title = format!("<title>{task} · {method} · trial {trial}: ");
                assert_eq!(svg.matches(&title).count(), 1, "{title}");
            }
        }
    }
    // Bars of one method share its colour: 6 lams bars.
    let lams = figure
        .shapes
        .iter()
        .find_map(|s| match s {
            Shape::Rect {
                role: Role::LegendSwatch,
                fill,
                ..
            } => Some(*fill),
            _ => None,
        })
        .unwrap();
    let lams_bars = svg
        .lines()
        .filter(|l| l.starts_with("<rect class=\"bar\"") && l.contains(&lams.hex()))
        .count();
    assert_eq!(lams_bars, 6);
    // Error bars (3 lines each) on every bar: every sd here is positive.
    assert_eq!(svg.matches("<line class=\"error-bar\"").count(), 45);
    assert!(svg.contains(">water-pouring</text>"));
    assert!(svg.contains(">trial 3</text>"));
}

#[test]
fn bar_heights_follow_the_means() {
    let figure = layout_figure(&table(), 960, 480);
    let heights: Vec<(String, f64)> = figure
        .shapes
        .iter()
        .filter_map(|s| match s {
            Shape::Rect {
                role: Role::Bar,
                h,
                title,
                ..
            } => Some((title.clone().unwrap(), *h)),
            _ => None,
        })
        .collect();
    let height = |prefix: &str| {
        heights
            .iter()
            .find(|(t, _)| t.starts_with(prefix))
            .map(|(_, h)| *h)
            .unwrap()
    };
    // 13 and 6.5 mean switches: twice as tall.
    let grouped = height("water-pouring · grouped · trial 1");
    let lams = height("book-storage · lams · trial 1");
    assert!((grouped / lams - 13.0 / 6.0).abs() < 1e-9);
}

fn png_size(bytes: &[u8]) -> (u32, u32) {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let reader = decoder.read_info().unwrap();
    let info = reader.info();
    (info.width, info.height)
}

fn decode(bytes: &[u8]) -> Vec<u8> {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let frame = reader.next_frame(&mut buf).unwrap();
    buf.truncate(frame.buffer_size());
    buf
}

#[test]
fn the_png_is_a_valid_png_of_the_stated_size() {
    let figure = layout_figure(&table(), 800, 400);
    let png = render_png(&figure, None).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(png_size(&png), (800, 400));
    let pixels = decode(&png);
    assert_eq!(pixels.len(), 800 * 400 * 3);
    // The lams colour is there (its bars).
    let lams = lams::report::figure::PALETTE[0];
    assert!(
        pixels
            .chunks(3)
            .filter(|p| p == &[lams.0, lams.1, lams.2])
            .count()
            > 1000
    );
}

#[test]
fn the_png_has_text_when_a_font_is_found() {
    let Some((_, font)) = lams::report::figure::find_system_font() else {
        eprintln!("no system font: PNG text not tested");
        return;
    };
    let figure = layout_figure(&table(), 640, 320);
    let plain = decode(&render_png(&figure, None).unwrap());
    let text = decode(&render_png(&figure, Some(&font)).unwrap());
    let differing = plain
        .chunks(3)
        .zip(text.chunks(3))
        .filter(|(a, b)| a != b)
        .count();
    assert!(differing > 500, "only {differing} pixels of text");
    assert!(render_png(&figure, Some(b"not a font")).is_err());
}

#[test]
fn report_writes_every_file_and_names_the_skipped_ones() {
    let out = tempfile::tempdir().unwrap();
    let opts = ReportOptions {
        stats: true,
        font: FontSource::NoText,
        ..ReportOptions::default()
    };
    let summary = report(&fixtures(), out.path(), &opts).unwrap();
    assert_eq!(summary.trials, 45);
    assert_eq!(summary.skipped, 1);
    assert!(summary.png_font.is_none());
    for name in [
        "report.md",
        "report.csv",
        "trials.csv",
        "switches.svg",
        "switches.png",
        "stats.csv",
    ] {
        assert!(out.path().join(name).is_file(), "{name}");
    }
    let text = summary.to_string();
    assert!(text.contains("not-a-log.jsonl"), "{text}");
    assert!(text.contains("not \"log-start\""), "{text}");
    assert!(text.contains("torn"), "{text}");
    assert!(text.contains("the PNG has no text"), "{text}");
    let md = std::fs::read_to_string(out.path().join("report.md")).unwrap();
    assert!(md.contains("## Wilcoxon signed-rank tests"));
    let trials_csv = std::fs::read_to_string(out.path().join("trials.csv")).unwrap();
    assert_eq!(trials_csv.lines().count(), 46);
    let png = std::fs::read(out.path().join("switches.png")).unwrap();
    assert_eq!(png_size(&png), (960, 480));
}

#[test]
fn report_errors_name_the_folder() {
    let empty = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let err = report(empty.path(), out.path(), &ReportOptions::default()).unwrap_err();
    assert!(err.to_string().contains("no usable session logs"), "{err}");
    let missing = empty.path().join("nope");
    let err = report(&missing, out.path(), &ReportOptions::default()).unwrap_err();
    assert!(err.to_string().contains("nope"), "{err}");
    let opts = ReportOptions {
        width: 10,
        ..ReportOptions::default()
    };
    assert!(report(&fixtures(), out.path(), &opts).is_err());
    let opts = ReportOptions {
        font: FontSource::File(fixtures().join("misc/notes.txt")),
        ..ReportOptions::default()
    };
    let err = report(&fixtures(), out.path(), &opts).unwrap_err();
    assert!(err.to_string().contains("notes.txt"), "{err}");
}

#[test]
fn a_torn_last_line_is_skipped_with_a_warning_and_fallbacks_apply() {
    let path = fixtures().join("P03/book-storage-static-llm-t3.jsonl");
    let (record, warnings) = read_log(&path).unwrap();
    assert_eq!(record.id.participant, "P03");
    assert_eq!(record.id.trial, 3);
    let m = record.metrics;
    assert_eq!(m.manual_switches, 9);
    assert_eq!(m.task_time_ms, 45_300 - 500);
    assert!(!m.completed);
    assert!(!m.ended);
    assert_eq!(m.switching_ms, 9 * 2800);
    assert_eq!(m.llm_calls, 10);
    assert_eq!(m.tokens, 1000);
    let lines = std::fs::read_to_string(&path).unwrap().lines().count();
    assert!(
        warnings
            .iter()
            .any(|w| w.line == Some(lines) && w.message.contains("torn")),
        "{warnings:?}"
    );
    assert!(warnings.iter().any(|w| w.message.contains("no trial-end")));
}

const START: &str = r#"{"event":"log-start","schema":1,"participant":"P09","task":"t","layout":1,"trial":1,"method":"grouped","started":"x","lams_version":"0.1.0"}"#;

#[test]
fn switching_time_runs_start_at_the_stop_and_end_at_the_counting_movement() {
    let log = format!(
        "{START}\n{}",
        [
            r#"{"event":"trial-start","at_ms":0}"#,
            // Run 1: stop 1000, two D-pad presses, counted at 2500: 1.5 s.
            r#"{"event":"stick","at_ms":500,"x":0.5,"y":0}"#,
            r#"{"event":"stop","at_ms":1000,"reason":"neutral"}"#,
            r#"{"event":"mode-change","at_ms":1600,"initiator":"manual"}"#,
            r#"{"event":"mode-change","at_ms":2000,"initiator":"manual"}"#,
            r#"{"event":"stick","at_ms":2500,"x":0.0,"y":0.4}"#,
            r#"{"event":"manual-switches","at_ms":2500,"added":2,"total":2}"#,
            // Run 2: grouped, stop 4000, presses 4300 and 4700, counted at 5000: 0.7 s.
            r#"{"event":"stop","at_ms":4000,"reason":"neutral"}"#,
            r#"{"event":"stick","at_ms":4010,"x":0.0,"y":0.0}"#,
            r#"{"event":"mode-change","at_ms":4300,"initiator":"grouped"}"#,
            r#"{"event":"mode-change","at_ms":4700,"initiator":"grouped"}"#,
            r#"{"event":"manual-switches","at_ms":5000,"added":2,"total":4}"#,
            // Run 3: no stop before it (at the start of a movement-less stretch): from the
            // press at 6000 to its record at 6400: 0.4 s.
            r#"{"event":"mode-change","at_ms":6000,"initiator":"manual"}"#,
            r#"{"event":"manual-switches","at_ms":6400,"added":1,"total":5}"#,
            // An LLM change between a stop and a press does not open or close a run.
            r#"{"event":"stop","at_ms":7000,"reason":"neutral"}"#,
            r#"{"event":"mode-change","at_ms":8500,"initiator":"llm"}"#,
            r#"{"event":"mode-change","at_ms":9000,"initiator":"manual"}"#,
            r#"{"event":"manual-switches","at_ms":9500,"added":1,"total":6}"#,
            // Run 5 never counted (the trial ends): up to its last press, 0.2 s.
            r#"{"event":"stop","at_ms":10000,"reason":"watchdog"}"#,
            r#"{"event":"mode-change","at_ms":10200,"initiator":"manual"}"#,
            r#"{"event":"trial-end","at_ms":11000,"switches":7,"success":false,"reason":"quit"}"#,
        ]
        .join("\n")
    );
    let (record, warnings) = parse_log(Path::new("inline.jsonl"), &log).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    let m = record.metrics;
    assert_eq!(m.switching_ms, 1500 + 700 + 400 + 2500 + 200);
    assert_eq!(m.manual_switches, 7);
    assert_eq!(m.task_time_ms, 11_000);
    assert!(!m.completed);
    assert!(m.ended);
}

#[test]
fn logs_are_read_tolerantly_and_bad_ones_are_refused_with_their_line() {
    let path = Path::new("x.jsonl");
    // A broken middle line, an event without at_ms, unknown events: warnings only.
    let log = format!(
        "{START}\n{{\"event\":\"trial-start\",\"at_ms\":100}}\nnot json\n{{\"event\":\"stop\"}}\n\
         {{\"event\":\"warp-drive\",\"at_ms\":5,\"x\":[1]}}\n\
         {{\"event\":\"manual-switches\",\"at_ms\":900,\"total\":3}}\n"
    );
    let (record, warnings) = parse_log(path, &log).unwrap();
    assert_eq!(record.metrics.manual_switches, 3);
    assert_eq!(record.metrics.task_time_ms, 800);
    let lines: Vec<Option<usize>> = warnings.iter().map(|w| w.line).collect();
    assert_eq!(lines, [Some(3), Some(4), None]);

    let err = parse_log(path, "{\"event\":\"trial-start\",\"at_ms\":0}\n").unwrap_err();
    assert!(
        err.to_string()
            .starts_with("x.jsonl:1: not a lams session log"),
        "{err}"
    );
    let err = parse_log(path, "\n\n{\"event\":\"log-start\",\"task\":\"t\"}\n").unwrap_err();
    assert!(err.to_string().starts_with("x.jsonl:3:"), "{err}");
    assert!(parse_log(path, "").is_err());
    assert!(parse_log(path, "\u{0}\u{ff}garbage").is_err());
    // Huge or negative numbers do not panic.
    let log = format!(
        "{START}\n{{\"event\":\"trial-start\",\"at_ms\":18446744073709551615}}\n\
         {{\"event\":\"task-complete\",\"at_ms\":-5}}\n{{\"event\":\"llm-answer\",\"at_ms\":1e300,\"tokens\":7}}\n\
         {{\"event\":\"llm-answer\",\"at_ms\":3,\"tokens\":18446744073709551615}}\n\
         {{\"event\":\"llm-answer\",\"at_ms\":2,\"tokens\":5}}\n"
    );
    let (record, _) = parse_log(path, &log).unwrap();
    assert_eq!(record.metrics.tokens, u64::MAX);
    assert_eq!(record.metrics.task_time_ms, 0);
}

#[test]
fn wilcoxon_matches_darwins_plants_exactly() {
    // Fisher's Design of Experiments (Darwin's cross- vs self-fertilised plants), the example
    // of SciPy's documentation: W = 24, exact two-sided p = 1352 / 2^15.
    let d = [
        6.0, 8.0, 14.0, 16.0, 23.0, 24.0, 28.0, 29.0, 41.0, -48.0, 49.0, 56.0, 60.0, -67.0, 75.0,
    ];
    let w = wilcoxon(&d);
    assert_eq!(w.n, 15);
    assert_eq!(w.w, 24.0);
    assert_eq!(w.w_plus, 96.0);
    assert_eq!(w.method, PMethod::Exact);
    assert!(close(w.p.unwrap(), 0.041259765625));
}

#[test]
fn wilcoxon_small_cases_by_hand() {
    // All five positive: only 1 of 32 sign patterns is as extreme on each side.
    let w = wilcoxon(&[1.0, 2.0, 3.0, 4.0, 5.0]);
    assert_eq!((w.w, w.n), (0.0, 5));
    assert!(close(w.p.unwrap(), 2.0 / 32.0));
    // Zeros are dropped: n = 2, W+ = 0 → p = 2 · 1/4.
    let w = wilcoxon(&[-2.0, 0.0, -4.0]);
    assert_eq!((w.w, w.n), (0.0, 2));
    assert!(close(w.p.unwrap(), 0.5));
    // Ties, exact: |d| = 1, 1, 2 → ranks 1.5, 1.5, 3; W+ = 1.5 (one +1).
    // Sign patterns with W+ ≤ 1.5: {} and either 1.5 alone → 3 of 8; p = 6/8.
    let w = wilcoxon(&[1.0, -1.0, -2.0]);
    assert_eq!(w.w_plus, 1.5);
    assert!(close(w.p.unwrap(), 0.75));
    // The example of docs/study.md: with tied ranks (1.5, 1.5) the exact p is over the
    // observed mid-ranks, 12 of 128 sign patterns, where an exact p over untied ranks 1…7
    // (SciPy's "exact") gives 10 of 128.
    let w = wilcoxon(&[1.0, 1.0, 2.0, 3.0, 4.0, 5.0, -2.0]);
    assert_eq!((w.w, w.n, w.method), (3.5, 7, PMethod::Exact));
    assert!(close(w.p.unwrap(), 0.09375), "{:?}", w.p);
    // Nothing to test.
    assert_eq!(wilcoxon(&[0.0, 0.0]).p, None);
    assert_eq!(wilcoxon(&[]).p, None);
    assert_eq!(wilcoxon(&[f64::NAN]).n, 0);
}

#[test]
fn wilcoxon_normal_approximation_by_hand() {
    // n = 30 > 25: ranks 1..=10 negative. W− = 55, W+ = 410, mean 232.5,
    // var = 30·31·61/24 = 2363.75, z = 177.5 / 48.6184… = 3.65088…
    let d: Vec<f64> = (1..=30)
        .map(|k| if k <= 10 { -(k as f64) } else { k as f64 })
        .collect();
    let w = wilcoxon(&d);
    assert_eq!(w.method, PMethod::Normal);
    assert_eq!((w.w, w.w_plus), (55.0, 410.0));
    let z: f64 = 177.5 / 2363.75f64.sqrt();
    assert!(close(w.p.unwrap(), erfc(z / std::f64::consts::SQRT_2)));
    assert!((w.p.unwrap() - 2.613431e-4).abs() < 1e-9, "{:?}", w.p);
    // With ties: 26 equal |d|, 20 positive. Ranks all 13.5, W+ = 270, mean 175.5,
    // var = 26·27·53/24 − (26³ − 26)/48 = 1550.25 − 365.625 = 1184.625.
    let d: Vec<f64> = (0..26).map(|k| if k < 20 { 1.0 } else { -1.0 }).collect();
    let w = wilcoxon(&d);
    assert_eq!(w.w_plus, 270.0);
    let z: f64 = 94.5 / 1184.625f64.sqrt();
    assert!(close(w.p.unwrap(), erfc(z / std::f64::consts::SQRT_2)));
    assert!((w.p.unwrap() - 0.006039559).abs() < 1e-8, "{:?}", w.p);
}

#[test]
fn erfc_matches_known_values() {
    for (x, v) in [
        (0.0, 1.0),
        (0.5, 0.4795001221869535),
        (1.0, 0.15729920705028513),
        (2.0, 0.004677734981047266),
        (3.5, 7.430983723414128e-7),
        (6.0, 2.1519736712498913e-17),
        (-1.0, 1.8427007929497148),
    ] {
        let got = erfc(x);
        assert!((got - v).abs() <= 1e-12 * v, "erfc({x}) = {got}, not {v}");
    }
}

#[test]
fn holm_on_known_p_values() {
    let adjusted = holm(&[Some(0.01), Some(0.04), Some(0.03), Some(0.005)]);
    let expected = [0.03, 0.06, 0.06, 0.02];
    for (a, e) in adjusted.iter().zip(expected) {
        assert!(close(a.unwrap(), e), "{adjusted:?}");
    }
    // Untested pairs are not in the family; adjusted values are capped at 1.
    assert_eq!(
        holm(&[Some(0.2), None, Some(0.6)]),
        [Some(0.4), None, Some(0.6)]
    );
    assert_eq!(holm(&[Some(0.5), Some(0.9)]), [Some(1.0), Some(1.0)]);
}

#[test]
fn fixture_tests_pair_by_participant_and_correct_per_task_and_trial() {
    let trials = read_logs(&fixtures()).unwrap().trials;
    let tests = pairwise_tests(&trials);
    // book: 1 pair × 3 trials; water: 3 pairs × 3 trials.
    assert_eq!(tests.len(), 12);
    let find = |a: &str, b: &str| {
        tests
            .iter()
            .find(|t| {
                t.task == "water-pouring" && t.trial == 1 && t.method_a == a && t.method_b == b
            })
            .unwrap()
    };
    // lams − static-llm: −2, 0, −4 → n 2, p 0.5; the other two: n 3, W+ 0, p 0.25.
    let t = find("lams", "static-llm");
    assert_eq!((t.pairs, t.test.n, t.test.w), (3, 2, 0.0));
    assert!(close(t.test.p.unwrap(), 0.5));
    let t = find("lams", "grouped");
    assert!(close(t.test.p.unwrap(), 0.25));
    // Holm over {0.5, 0.25, 0.25}: 0.75 for all three.
    for (a, b) in [
        ("lams", "static-llm"),
        ("lams", "grouped"),
        ("static-llm", "grouped"),
    ] {
        assert!(close(find(a, b).p_holm.unwrap(), 0.75));
    }
}

#[test]
fn the_stats_table_is_as_reviewed() {
    let trials = read_logs(&fixtures()).unwrap().trials;
    insta::assert_snapshot!(lams::report::stats::render_stats_markdown(&pairwise_tests(
        &trials
    )));
}

#[test]
fn command_line_arguments_become_options() {
    use clap::Parser;
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        report: lams::cli::report::ReportArgs,
    }
    let cli = Cli::try_parse_from(["lams", "logs", "--stats", "--no-png-text", "--width", "640"])
        .unwrap();
    let opts = cli.report.options();
    assert!(opts.stats);
    assert_eq!((opts.width, opts.height), (640, 480));
    assert_eq!(opts.font, FontSource::NoText);
    assert_eq!(cli.report.out, Path::new("report"));
    let cli = Cli::try_parse_from(["lams", "logs", "--font", "/x.ttf"]).unwrap();
    assert_eq!(cli.report.options().font, FontSource::File("/x.ttf".into()));
    assert!(Cli::try_parse_from(["lams", "logs", "--width", "10"]).is_err());
    assert!(Cli::try_parse_from(["lams", "logs", "--font", "a", "--no-png-text"]).is_err());
}

mod no_panics {
    use super::*;
    use proptest::prelude::*;

    const EVENTS: &[&str] = &[
        "trial-start",
        "trial-end",
        "mode-change",
        "manual-switches",
        "stop",
        "stick",
        "task-complete",
        "llm-request",
        "llm-answer",
        "log-start",
    ];

    fn value() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("null".to_string()),
            Just("\"manual\"".to_string()),
            Just("\"grouped\"".to_string()),
            Just("true".to_string()),
            Just("-1".to_string()),
            Just("1e400".to_string()),
            Just("18446744073709551615".to_string()),
            (0u64..100_000).prop_map(|v| v.to_string()),
            (-2.0f64..2.0).prop_map(|v| v.to_string()),
        ]
    }

    fn line() -> impl Strategy<Value = String> {
        prop_oneof![
            (
                proptest::sample::select(EVENTS),
                value(),
                value(),
                value(),
                value()
            )
                .prop_map(|(e, at, a, b, c)| format!(
                    "{{\"event\":\"{e}\",\"at_ms\":{at},\"initiator\":{a},\"total\":{b},\"x\":{c},\"switches\":{b},\"tokens\":{c}}}"
                )),
            ".{0,40}",
        ]
    }

    proptest! {
        #[test]
        fn any_lines_after_a_log_start_read_without_panicking(
            lines in proptest::collection::vec(line(), 0..30),
            torn in any::<bool>(),
        ) {
            let mut text = format!("{START}\n{}", lines.join("\n"));
            if !torn {
                text.push('\n');
            }
            let (record, _) = parse_log(Path::new("p.jsonl"), &text).unwrap();
            let table = StudyTable::aggregate(std::slice::from_ref(&record));
            let figure = layout_figure(&table, 300, 200);
            let _ = render_svg(&figure);
            prop_assert!(render_png(&figure, None).is_ok());
            let _ = pairwise_tests(&[record]);
        }

        #[test]
        fn wilcoxon_p_is_a_probability(d in proptest::collection::vec(-5i32..5, 0..40)) {
            let d: Vec<f64> = d.into_iter().map(f64::from).collect();
            let w = wilcoxon(&d);
            if let Some(p) = w.p {
                prop_assert!((0.0..=1.0).contains(&p), "{p}");
            }
            let n = w.n as f64;
            prop_assert!(w.w <= n * (n + 1.0) / 4.0);
        }
    }
}

#[test]
fn a_trial_logged_twice_is_counted_once_with_a_warning() {
    let logs = tempfile::tempdir().unwrap();
    let original = fixtures().join("P01/water-pouring-lams-t1.jsonl");
    std::fs::create_dir_all(logs.path().join("b/c")).unwrap();
    std::fs::copy(&original, logs.path().join("a.jsonl")).unwrap();
    std::fs::copy(&original, logs.path().join("b/c/again.jsonl")).unwrap();
    std::fs::write(logs.path().join("b/ignored.json"), "{}").unwrap();
    let trials = read_logs(&logs.path().join("a.jsonl")).unwrap().trials;
    assert_eq!(trials.len(), 1, "a single file is a folder of one log");
    let read = read_logs(logs.path()).unwrap();
    let (trials, skipped, warnings) = (read.trials, read.skipped, read.warnings);
    assert_eq!((trials.len(), skipped), (1, 1));
    assert!(trials[0].file.ends_with("a.jsonl"));
    assert!(warnings[0].file.ends_with("b/c/again.jsonl"));
    assert!(warnings[0].message.contains("a.jsonl"), "{:?}", warnings[0]);
}
