//! The methods lams knows: one `Method`, by which the command line, the config, the logs and
//! the study plan all name a method, and the one place that builds a method's `ModeSwitcher`.
//!
//! A method's name is written once, in `Method::name`; `Display`, `FromStr`, serde and clap
//! all read it from there.

use super::baselines::{Grouped, Manual};
use super::lams::{Lams, LamsConfig, Variant};
use super::{ModeSwitcher, heuristic, memory};
use crate::core::Mode;
use crate::core::action::PitchConvention;
use crate::core::learning::Learning;
use crate::core::prompt::Prompts;
use crate::core::task::Subtask;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Declares `Method` from one list of its variants and their names, so `Method::ALL` holds
/// every method by construction and `Method::name` has a name for each.
macro_rules! methods {
    ($( $(#[doc = $doc:literal])* $variant:ident => $name:literal, )+) => {
        /// A mode-switching method.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(into = "&'static str", try_from = "String")]
        pub enum Method {
            $( $(#[doc = $doc])* $variant, )+
        }

        impl Method {
            /// Every method, in the order the command line lists them.
            pub const ALL: [Method; [$($name),+].len()] = [$(Method::$variant),+];

            /// The method's name as the command line, the config and the logs spell it.
            pub const fn name(self) -> &'static str {
                match self {
                    $( Method::$variant => $name, )+
                }
            }
        }
    };
}

methods! {
    /// No automatic switching: the D-pad only.
    Manual => "manual",
    /// Grouped Mapping: X cycles four fixed modes.
    Grouped => "grouped",
    /// LAMS: an LLM predicts the mode, with rules learned from corrections.
    Lams => "lams",
    /// The LLM without rules (never learns).
    StaticLlm => "static-llm",
    /// LAMS ablation: always the most likely action.
    TopAction => "top-action",
    /// LAMS ablation: numbers instead of phrases in the state.
    NumState => "num-state",
    /// LAMS ablation: the examples themselves in the prompt instead of rules.
    DirectExamples => "direct-examples",
    /// No LLM: repeats the nearest remembered correction.
    Memory => "memory",
    /// The task split by hand into subtasks, each with a fixed mode.
    Heuristic => "heuristic",
}

/// How the user changes modes with a method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Switching {
    /// By hand with the D-pad, one direction at a time; the method never switches.
    DPad,
    /// By hand with X, which cycles fixed groups of modes; the D-pad is not used.
    Cycle,
    /// The method switches at its triggers (start, pause, grasp, release); the D-pad corrects
    /// it.
    Automatic,
}

/// What a method is like as the session, the screens and the simulated participant see it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Traits {
    pub switching: Switching,
    /// Whether the method asks an LLM (it needs a server, and the screen shows the predictor's
    /// state).
    pub asks_llm: bool,
    /// Whether the method may be asked as soon as the stick is let go (its answer is applied at
    /// the pause mark), so that a slow LLM costs no visible latency.
    pub prefetches: bool,
}

impl Method {
    /// The method's traits: the one place that says them.
    pub const fn traits(self) -> Traits {
        const BY_HAND: Traits = Traits {
            switching: Switching::DPad,
            asks_llm: false,
            prefetches: false,
        };
        const LLM: Traits = Traits {
            switching: Switching::Automatic,
            asks_llm: true,
            prefetches: true,
        };
        const NO_LLM: Traits = Traits {
            switching: Switching::Automatic,
            asks_llm: false,
            prefetches: false,
        };
        match self {
            Method::Manual => BY_HAND,
            Method::Grouped => Traits {
                switching: Switching::Cycle,
                ..BY_HAND
            },
            Method::Lams
            | Method::StaticLlm
            | Method::TopAction
            | Method::NumState
            | Method::DirectExamples => LLM,
            Method::Memory | Method::Heuristic => NO_LLM,
        }
    }

    /// Whether the method asks an LLM.
    pub const fn uses_llm(self) -> bool {
        self.traits().asks_llm
    }

    /// Whether the D-pad may change single directions (not with Grouped Mapping's X).
    pub const fn uses_dpad(self) -> bool {
        !matches!(self.traits().switching, Switching::Cycle)
    }

    /// Whether the method's name can be kept from the participant (a blind study): X cycling
    /// groups gives the method away.
    pub const fn can_be_hidden(self) -> bool {
        self.uses_dpad()
    }

    /// Which of the LLM methods this is, if it is one.
    pub fn variant(self) -> Option<Variant> {
        match self {
            Method::Lams => Some(Variant::Lams),
            Method::StaticLlm => Some(Variant::StaticLlm),
            Method::TopAction => Some(Variant::TopAction),
            Method::NumState => Some(Variant::NumState),
            Method::DirectExamples => Some(Variant::DirectExamples),
            Method::Manual | Method::Grouped | Method::Memory | Method::Heuristic => None,
        }
    }
}

impl From<Variant> for Method {
    fn from(variant: Variant) -> Method {
        match variant {
            Variant::Lams => Method::Lams,
            Variant::StaticLlm => Method::StaticLlm,
            Variant::TopAction => Method::TopAction,
            Variant::NumState => Method::NumState,
            Variant::DirectExamples => Method::DirectExamples,
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is none of the methods'.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown method '{name}'; methods: {}", method_names())]
pub struct UnknownMethod {
    pub name: String,
}

/// "manual, grouped, lams, …", for messages.
fn method_names() -> String {
    Method::ALL.map(Method::name).join(", ")
}

impl std::str::FromStr for Method {
    type Err = UnknownMethod;
    fn from_str(name: &str) -> Result<Method, UnknownMethod> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| UnknownMethod {
                name: name.to_string(),
            })
    }
}

impl From<Method> for &'static str {
    fn from(method: Method) -> &'static str {
        method.name()
    }
}

impl TryFrom<String> for Method {
    type Error = UnknownMethod;
    fn try_from(name: String) -> Result<Method, UnknownMethod> {
        name.parse()
    }
}

impl clap::ValueEnum for Method {
    fn value_variants<'a>() -> &'a [Self] {
        &Method::ALL
    }
    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.name()))
    }
}

/// Why a method cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MethodError {
    #[error("the heuristic method needs subtasks: this task file declares none")]
    NoSubtasks,
}

/// What the methods that learn or ask need besides their name.
#[derive(Clone)]
pub struct MethodSetup {
    pub prompts: Prompts,
    pub lams: LamsConfig,
    /// Which rotation "Pitch up" is (the config's `pitch_up`): the state's offsets and the
    /// prompt's words follow it.
    pub pitch: PitchConvention,
    /// What was learned before, for this participant and task.
    pub learning: Learning,
    /// The task's subtasks, for the heuristic baseline.
    pub subtasks: Vec<Subtask>,
}

impl Default for MethodSetup {
    fn default() -> Self {
        MethodSetup {
            prompts: Prompts::builtin(),
            lams: LamsConfig::default(),
            pitch: PitchConvention::default(),
            learning: Learning::default(),
            subtasks: Vec::new(),
        }
    }
}

/// The switcher of `method`, starting from `setup`.
pub fn method(method: Method, setup: &MethodSetup) -> Result<Box<dyn ModeSwitcher>, MethodError> {
    let llm = |variant: Variant| -> Box<dyn ModeSwitcher> {
        Box::new(Lams::new(
            variant,
            setup.prompts.clone(),
            setup.lams,
            setup.pitch,
            setup.learning.clone(),
        ))
    };
    Ok(match method {
        Method::Manual => Box::new(Manual {
            start: Mode::TRANSLATE,
        }),
        Method::Grouped => Box::new(Grouped::default()),
        Method::Lams => llm(Variant::Lams),
        Method::StaticLlm => llm(Variant::StaticLlm),
        Method::TopAction => llm(Variant::TopAction),
        Method::NumState => llm(Variant::NumState),
        Method::DirectExamples => llm(Variant::DirectExamples),
        Method::Memory => Box::new(memory::Memory::new(
            setup.lams.grounding,
            setup.pitch,
            setup.learning.clone(),
        )),
        Method::Heuristic if setup.subtasks.is_empty() => return Err(MethodError::NoSubtasks),
        Method::Heuristic => Box::new(heuristic::Heuristic::new(setup.subtasks.clone())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;
    use std::collections::HashSet;

    #[test]
    fn every_method_has_one_name_for_the_command_line_the_config_and_the_logs() {
        for m in Method::ALL {
            let name = m.name();
            assert_eq!(m.to_string(), name);
            assert_eq!(name.parse::<Method>(), Ok(m));
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{name}\""));
            assert_eq!(
                serde_json::from_str::<Method>(&format!("\"{name}\"")).unwrap(),
                m
            );
            assert_eq!(Method::from_str(name, false), Ok(m));
            let built = method(m, &MethodSetup::default());
            match built {
                Ok(switcher) => assert_eq!(switcher.method(), m),
                Err(e) => assert_eq!((m, e), (Method::Heuristic, MethodError::NoSubtasks)),
            }
        }
        assert_eq!(
            Method::ALL.len(),
            Method::ALL
                .map(Method::name)
                .iter()
                .collect::<HashSet<_>>()
                .len(),
            "one name each"
        );
    }

    #[test]
    fn the_traits_say_what_each_switcher_does() {
        let setup = MethodSetup {
            subtasks: vec![Subtask {
                name: "all of it".into(),
                mode: Mode::TRANSLATE,
                until: None,
            }],
            ..MethodSetup::default()
        };
        for m in Method::ALL {
            let t = m.traits();
            let mut switcher = method(m, &setup).unwrap();
            let start = switcher.start_mode();
            // Only the methods that cycle groups answer X.
            assert_eq!(
                switcher.on_cycle(&start).is_some(),
                t.switching == Switching::Cycle,
                "{m}"
            );
            // The LLM methods, and only they, have a prompt to ask with.
            assert_eq!(m.variant().is_some(), t.asks_llm, "{m}");
            assert_eq!(switcher.prompt_prefix().is_some(), t.asks_llm, "{m}");
            assert!(
                !t.prefetches || t.asks_llm,
                "{m}: only an LLM is worth prefetching"
            );
            assert_eq!(m.uses_dpad(), t.switching != Switching::Cycle, "{m}");
        }
        assert!(Method::Lams.traits().prefetches);
        assert_eq!(Method::Manual.traits().switching, Switching::DPad);
        assert_eq!(Method::Memory.traits().switching, Switching::Automatic);
        assert!(!Method::Grouped.can_be_hidden() && Method::Manual.can_be_hidden());
    }

    #[test]
    fn the_setups_pitch_convention_is_the_one_the_prompt_names() {
        for pitch in [PitchConvention::TipUp, PitchConvention::ThetaX] {
            let setup = MethodSetup {
                pitch,
                ..MethodSetup::default()
            };
            let prefix = method(Method::Lams, &setup).unwrap().prompt_prefix();
            assert!(
                prefix.unwrap().system.contains(pitch.description()),
                "{pitch:?}"
            );
        }
    }

    #[test]
    fn an_unknown_name_is_refused_naming_the_methods() {
        let e = "teleport".parse::<Method>().unwrap_err().to_string();
        assert!(
            e.starts_with("unknown method 'teleport'; methods: manual, grouped, lams"),
            "{e}"
        );
        let e = serde_json::from_str::<Method>("\"LAMS\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown method 'LAMS'"), "{e}");
    }
}
