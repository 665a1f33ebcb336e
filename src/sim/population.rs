//! A population of simulated participants: for each of a person's parameters
//! ([`ParticipantConfig`]), the distribution people's values are drawn from. A population is a
//! TOML file (`populations/<name>.toml`, built in, or the user's in
//! `<config dir>/populations/`, or any path), so a lab can model its own participants; the
//! draws are seeded, so a bench repeats exactly while its participants differ.

use super::participant::ParticipantConfig;
use crate::core::LineCol;
use crate::store::assets::{Assets, Origin};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The built-in populations.
pub const POPULATIONS: Assets = Assets {
    kind: "populations",
    ext: "toml",
    builtin: &[
        ("default", include_str!("../../populations/default.toml")),
        ("careful", include_str!("../../populations/careful.toml")),
    ],
};

/// A number drawn from a normal distribution cut to `[min, max]` (values outside are drawn
/// again); `sd = 0` gives the mean to everyone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normal {
    pub mean: f64,
    #[serde(default)]
    pub sd: f64,
    #[serde(default = "f64_min")]
    pub min: f64,
    #[serde(default = "f64_max")]
    pub max: f64,
}

fn f64_min() -> f64 {
    f64::MIN
}

fn f64_max() -> f64 {
    f64::MAX
}

/// A yes-or-no trait held by a share of people.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Share {
    /// From 0 to 1.
    pub share: f64,
}

/// The distributions of a population, one per parameter of [`ParticipantConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Population {
    /// What it models, for the bench's output.
    pub description: String,
    pub reaction_ms: Normal,
    pub patience_ms: Normal,
    pub press_gap_ms: Normal,
    pub noise: Normal,
    pub batching: Normal,
    pub tolerance_cm: Normal,
    pub tolerance_deg: Normal,
    pub translations_first: Share,
    pub slip: Normal,
    pub overshoot: Normal,
    pub overshoot_cm: Normal,
    pub familiarity: Normal,
}

/// A population parameter no person can be drawn from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidPopulation {
    #[error("{name}: numbers must be finite, and sd at least 0")]
    NotFinite { name: &'static str },
    #[error("{name}: min {min} is above max {max}")]
    Bounds {
        name: &'static str,
        min: f64,
        max: f64,
    },
    #[error(
        "{name}: mean {mean} must lie within {min}..={max} (its bounds, and what the parameter allows)"
    )]
    Mean {
        name: &'static str,
        mean: f64,
        min: f64,
        max: f64,
    },
    #[error("translations_first: share {0} must be from 0 to 1")]
    Share(f64),
}

#[derive(Debug, thiserror::Error)]
pub enum PopulationError {
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: {reason}")]
    Invalid {
        path: String,
        reason: InvalidPopulation,
    },
    #[error("cannot read population {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("unknown population '{name}'; populations: {known} (or give a file's path)")]
    Unknown { name: String, known: String },
}

/// splitmix64 over the seed and the participant number: one stream per person.
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> u64 {
        crate::core::splitmix64(&mut self.0)
    }

    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self, d: &Normal) -> f64 {
        if d.sd <= 0.0 {
            return d.mean.clamp(d.min, d.max);
        }
        for _ in 0..32 {
            // Box–Muller.
            let (u, v) = (self.uniform(), self.uniform());
            let z = (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos();
            let x = d.mean + d.sd * z;
            if (d.min..=d.max).contains(&x) {
                return x;
            }
        }
        d.mean.clamp(d.min, d.max)
    }
}

impl Population {
    /// Parses a population file's text; `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<Population, PopulationError> {
        let p: Population = toml::from_str(text).map_err(|e| {
            let at = LineCol::of(text, e.span().map_or(0, |s| s.start));
            PopulationError::Parse {
                path: path.into(),
                line: at.line,
                column: at.column,
                message: e.message().to_string(),
            }
        })?;
        p.validate().map_err(|reason| PopulationError::Invalid {
            path: path.into(),
            reason,
        })?;
        Ok(p)
    }

    /// A built-in or user population by name, or a file by path.
    pub fn load(
        name_or_path: &str,
        config_dir: Option<&Path>,
    ) -> Result<Population, PopulationError> {
        let read = |path: &Path| {
            std::fs::read_to_string(path).map_err(|source| PopulationError::Read {
                path: path.display().to_string(),
                source,
            })
        };
        let path = Path::new(name_or_path);
        if name_or_path.ends_with(".toml") || path.components().count() > 1 {
            return Population::parse(&read(path)?, name_or_path);
        }
        let asset = POPULATIONS
            .find(name_or_path, config_dir)
            .map_err(|e| PopulationError::Read {
                path: e.path.display().to_string(),
                source: e.source,
            })?
            .ok_or_else(|| PopulationError::Unknown {
                name: name_or_path.into(),
                known: POPULATIONS.names().collect::<Vec<_>>().join(", "),
            })?;
        let shown = match &asset.origin {
            Origin::File(p) => p.display().to_string(),
            Origin::Builtin => PathBuf::from(format!("populations/{name_or_path}.toml"))
                .display()
                .to_string(),
        };
        Population::parse(&asset.text, &shown)
    }

    fn validate(&self) -> Result<(), InvalidPopulation> {
        let ranges: [(&str, &Normal, f64, f64); 11] = [
            ("reaction_ms", &self.reaction_ms, 0.0, 5000.0),
            ("patience_ms", &self.patience_ms, 0.0, 20000.0),
            ("press_gap_ms", &self.press_gap_ms, 0.0, 5000.0),
            ("noise", &self.noise, 0.0, 1.0),
            ("batching", &self.batching, 0.0, 1.0),
            ("tolerance_cm", &self.tolerance_cm, 0.0, 2.0),
            ("tolerance_deg", &self.tolerance_deg, 0.0, 6.0),
            ("slip", &self.slip, 0.0, 1.0),
            ("overshoot", &self.overshoot, 0.0, 1.0),
            ("overshoot_cm", &self.overshoot_cm, 0.0, 10.0),
            ("familiarity", &self.familiarity, 0.0, 1.0),
        ];
        for (name, d, lo, hi) in ranges {
            let ok = |v: f64| v.is_finite() || v == f64::MIN || v == f64::MAX;
            if !(ok(d.mean) && d.sd.is_finite() && d.sd >= 0.0 && ok(d.min) && ok(d.max)) {
                return Err(InvalidPopulation::NotFinite { name });
            }
            if d.min > d.max {
                return Err(InvalidPopulation::Bounds {
                    name,
                    min: d.min,
                    max: d.max,
                });
            }
            let (min, max) = (d.min.max(lo), d.max.min(hi));
            if !(min..=max).contains(&d.mean) {
                return Err(InvalidPopulation::Mean {
                    name,
                    mean: d.mean,
                    min,
                    max,
                });
            }
        }
        let s = self.translations_first.share;
        if !(0.0..=1.0).contains(&s) {
            return Err(InvalidPopulation::Share(s));
        }
        Ok(())
    }

    /// Participant `p`'s parameters (0-based), drawn with `seed`: the same person in every
    /// trial and run with this seed. `base` gives what is not drawn (seed, deadzone, pitch).
    pub fn person(&self, p: usize, seed: u64, base: &ParticipantConfig) -> ParticipantConfig {
        let mut d = Draw(seed ^ (p as u64 + 1).wrapping_mul(0xa076_1d64_78bd_642f));
        // Each parameter bounded by what it allows, whatever the file's bounds.
        let mut n = |dist: &Normal, lo: f64, hi: f64| d.normal(dist).clamp(lo, hi);
        let reaction_ms = n(&self.reaction_ms, 0.0, 5000.0).round() as u64;
        let patience_ms = n(&self.patience_ms, 0.0, 20000.0).round() as u64;
        let press_gap_ms = n(&self.press_gap_ms, 0.0, 5000.0).round() as u64;
        let noise = n(&self.noise, 0.0, 1.0);
        let batching = n(&self.batching, 0.0, 1.0);
        let tolerance_cm = n(&self.tolerance_cm, 0.0, 2.0);
        let tolerance_deg = n(&self.tolerance_deg, 0.0, 6.0);
        let slip = n(&self.slip, 0.0, 1.0);
        let overshoot = n(&self.overshoot, 0.0, 1.0);
        let overshoot_cm = n(&self.overshoot_cm, 0.0, 10.0);
        let familiarity = n(&self.familiarity, 0.0, 1.0);
        let translations_first = d.uniform() < self.translations_first.share;
        ParticipantConfig {
            reaction_ms,
            patience_ms,
            press_gap_ms,
            noise,
            batching,
            tolerance_cm,
            tolerance_deg,
            translations_first,
            slip,
            overshoot,
            overshoot_cm,
            familiarity,
            ..*base
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_populations_parse_and_draw_people_who_differ_and_repeat() {
        for name in POPULATIONS.names() {
            Population::load(name, None).unwrap();
        }
        let pop = Population::load("default", None).unwrap();
        let base = ParticipantConfig::default();
        let people: Vec<ParticipantConfig> = (0..10).map(|p| pop.person(p, 1, &base)).collect();
        assert_eq!(
            people,
            (0..10).map(|p| pop.person(p, 1, &base)).collect::<Vec<_>>()
        );
        assert_ne!(people[0], people[1]);
        assert_ne!(
            people[0],
            pop.person(0, 2, &base),
            "another seed, another person"
        );
        for p in &people {
            assert!((0.0..=1.0).contains(&p.batching));
            assert!(p.tolerance_cm <= 2.0 && p.tolerance_deg <= 6.0);
            assert!(p.press_gap_ms >= pop.press_gap_ms.min as u64);
        }
        let careful = Population::load("careful", None).unwrap();
        assert_eq!(
            careful.person(3, 9, &base).batching,
            careful.person(4, 1, &base).batching
        );
    }

    #[test]
    fn a_bad_population_is_named_with_its_line() {
        let text = POPULATIONS.builtin("default").unwrap();
        let bad = text.replacen("[batching]", "[batchin]", 1);
        let e = Population::parse(&bad, "p.toml").unwrap_err().to_string();
        assert!(e.starts_with("p.toml:"), "{e}");
        let bad = text.replacen("[slip]\nmean = ", "[slip]\nmean = 4.0 # ", 1);
        assert_ne!(bad, text);
        let e = Population::parse(&bad, "p.toml").unwrap_err().to_string();
        assert!(e.contains("slip: mean 4"), "{e}");
        let e = Population::load("crowd", None).unwrap_err().to_string();
        assert!(e.contains("unknown population 'crowd'"), "{e}");
    }
}
