//! The TOML files people edit, read as lams reads them from disk: the config (over the profile
//! it names), a task (its layouts made into scenes, a random layout drawn from `[random]`), a
//! profile (checked as a config's settings), a population (people drawn from it), an input
//! mapping, a theme, and a prompt template. The first byte picks the kind; the rest is the
//! file. Every error names the file it was given, and a TOML error its line and column.
#![no_main]
lams_fuzz::capped!();

use lams::core::prompt::{PromptError, Prompts, TEMPLATES};
use lams::core::task::{Task, TaskError};
use lams::input::mapping::{self, MappingError};
use lams::sim::participant::ParticipantConfig;
use lams::sim::population::{Population, PopulationError};
use lams::store::assets::Origin;
use lams::store::config::{Config, ConfigError};
use lams::store::profile::{Profile, ProfileError};
use lams::tui::theme::{Theme, ThemeError};
use std::path::{Path, PathBuf};

fuzz_target!(|data: &[u8]| {
    let Some((&kind, rest)) = data.split_first() else {
        return;
    };
    // Every loader reads the file with `read_to_string`: text that is not UTF-8 stops there.
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    match kind % 7 {
        0 => config(text),
        1 => task(text),
        2 => profile(text),
        3 => population(text),
        4 => input_mapping(text),
        5 => theme(text),
        _ => prompt(kind, text),
    }
});

/// The error names `path`.
fn names(e: &impl std::fmt::Display, path: &str) -> String {
    let shown = e.to_string();
    assert!(
        shown.contains(path),
        "the error does not name {path}: {shown}"
    );
    shown
}

fn config(text: &str) {
    let path = Path::new("/fuzz/config.toml");
    if let Err(e) = Config::parse(text, path) {
        if let ConfigError::Parse(t) = &e {
            assert!(t.line >= 1 && t.column >= 1, "{e}");
        }
        names(&e, "/fuzz/config.toml");
    }
}

fn task(text: &str) {
    let origin = "/fuzz/tasks/fuzz.toml";
    let mut task = match Task::parse(text, origin) {
        Ok(t) => t,
        Err(e) => {
            if let TaskError::Parse { at, .. } = &e {
                assert!(at.is_some(), "a TOML error with no place: {e}");
            }
            names(&e, origin);
            return;
        }
    };
    for layout in 0..task.layouts.len() {
        task.scene(layout)
            .expect("every layout of a read task makes a scene");
    }
    let bounds = lams::cli::layout_bounds(&Config::default());
    if task.random.is_some() {
        match task.push_random_layout(text.len() as u64, &bounds) {
            Ok(n) => {
                task.scene(n).expect("a drawn layout makes a scene");
            }
            Err(e) => {
                names(&e, origin);
            }
        }
    }
}

fn profile(text: &str) {
    let path = PathBuf::from("/fuzz/profiles/fuzz.toml");
    let origin = Origin::File(path.clone());
    match Profile::parse("fuzz", text.to_string(), origin, path) {
        Ok(p) => {
            if let Err(e) = Config::of_profile(&p) {
                names(&e, "/fuzz/profiles/fuzz.toml");
            }
        }
        Err(e) => {
            if let ProfileError::Parse(t) = &e {
                assert!(t.line >= 1 && t.column >= 1, "{e}");
            }
            names(&e, "/fuzz/profiles/fuzz.toml");
        }
    }
}

fn population(text: &str) {
    let path = "/fuzz/populations/fuzz.toml";
    match Population::parse(text, path) {
        Ok(p) => {
            let base = ParticipantConfig::default();
            for person in 0..4 {
                let _ = p.person(person, text.len() as u64, &base);
            }
        }
        Err(e) => {
            if let PopulationError::Parse { line, column, .. } = &e {
                assert!(*line >= 1 && *column >= 1, "{e}");
            }
            names(&e, path);
        }
    }
}

fn input_mapping(text: &str) {
    let origin = "/fuzz/inputs/fuzz.toml";
    if let Err(e) = mapping::parse(text, origin, "fuzz") {
        assert!(
            matches!(e, MappingError::Invalid { .. }),
            "parsing text is not reading a file: {e}"
        );
        names(&e, origin);
    }
}

fn theme(text: &str) {
    let origin = "/fuzz/themes/fuzz.toml";
    if let Err(e) = Theme::parse(text, origin) {
        if let ThemeError::Syntax { line, column, .. } = &e {
            assert!(*line >= 1 && *column >= 1, "{e}");
        }
        names(&e, origin);
    }
}

fn prompt(kind: u8, text: &str) {
    // Which template the text replaces, as a user's `prompts/<name>.md` does.
    let (name, _) = TEMPLATES[kind as usize / 7 % TEMPLATES.len()];
    if let Err(e) = Prompts::with_overrides([(name, text.to_string())]) {
        if matches!(
            e,
            PromptError::UnknownPlaceholder { .. } | PromptError::Unclosed { .. }
        ) {
            names(&e, name);
        } else {
            panic!("a template's text is not a file to read: {e}");
        }
    }
}
