//! The methods lams knows: one `Method`, by which the command line, the config, the logs and
//! the study plan all name a method, and the one place that builds a method's `ModeSwitcher`.
//!
//! A method's name is written once, in `Method::name`; `Display`, `FromStr`, serde and clap
//! all read it from there.

use super::baselines::{Grouped, Manual};
use super::lams::{Lams, LamsConfig, Variant};
use super::{ModeSwitcher, heuristic, memory};
use crate::core::Mode;
use crate::core::learning::Learning;
use crate::core::prompt::Prompts;
use crate::core::task::Subtask;
use serde::{Deserialize, Serialize};
use std::fmt;

/// A mode-switching method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum Method {
    /// No automatic switching: the D-pad only.
    Manual,
    /// Grouped Mapping: X cycles four fixed modes.
    Grouped,
    /// LAMS: an LLM predicts the mode, with rules learned from corrections.
    Lams,
    /// The LLM without rules (never learns).
    StaticLlm,
    /// LAMS ablation: always the most likely action.
    TopAction,
    /// LAMS ablation: numbers instead of phrases in the state.
    NumState,
    /// LAMS ablation: the examples themselves in the prompt instead of rules.
    DirectExamples,
    /// No LLM: repeats the nearest remembered correction.
    Memory,
    /// The task split by hand into subtasks, each with a fixed mode.
    Heuristic,
}

impl Method {
    pub const ALL: [Method; 9] = [
        Method::Manual,
        Method::Grouped,
        Method::Lams,
        Method::StaticLlm,
        Method::TopAction,
        Method::NumState,
        Method::DirectExamples,
        Method::Memory,
        Method::Heuristic,
    ];

    /// The method's name as the command line, the config and the logs spell it.
    pub const fn name(self) -> &'static str {
        match self {
            Method::Manual => "manual",
            Method::Grouped => "grouped",
            Method::Lams => "lams",
            Method::StaticLlm => "static-llm",
            Method::TopAction => "top-action",
            Method::NumState => "num-state",
            Method::DirectExamples => "direct-examples",
            Method::Memory => "memory",
            Method::Heuristic => "heuristic",
        }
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

    /// Whether the method asks an LLM.
    pub fn uses_llm(self) -> bool {
        self.variant().is_some()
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
