//! The methods lams knows, by name, and the one place that builds a method from its name and
//! what it starts from.

use super::baselines::{Grouped, Manual};
use super::{ModeSwitcher, heuristic, lams, memory};
use crate::core::Mode;
use crate::core::learning::Learning;

/// The methods lams knows, by name.
pub const METHODS: &[&str] = &[
    "manual",
    "grouped",
    "lams",
    "static-llm",
    "top-action",
    "num-state",
    "direct-examples",
    "memory",
    "heuristic",
];

/// Whether a method asks an LLM.
pub fn uses_llm(name: &str) -> bool {
    lams::Variant::from_name(name).is_some()
}

/// What the methods that learn or ask need besides their name.
#[derive(Clone)]
pub struct MethodSetup {
    pub prompts: crate::core::prompt::Prompts,
    pub lams: lams::LamsConfig,
    /// What was learned before, for this participant and task.
    pub learning: Learning,
    /// The task's subtasks, for the heuristic baseline.
    pub subtasks: Vec<crate::store::task::Subtask>,
}

impl Default for MethodSetup {
    fn default() -> Self {
        MethodSetup {
            prompts: crate::core::prompt::Prompts::builtin(),
            lams: lams::LamsConfig::default(),
            learning: Learning::default(),
            subtasks: Vec::new(),
        }
    }
}

pub fn method(name: &str, setup: &MethodSetup) -> Result<Box<dyn ModeSwitcher>, String> {
    if let Some(variant) = lams::Variant::from_name(name) {
        return Ok(Box::new(lams::Lams::new(
            variant,
            setup.prompts.clone(),
            setup.lams,
            setup.learning.clone(),
        )));
    }
    match name {
        "manual" => Ok(Box::new(Manual {
            start: Mode::TRANSLATE,
        })),
        "grouped" => Ok(Box::new(Grouped::default())),
        "heuristic" if setup.subtasks.is_empty() => {
            Err("the heuristic method needs subtasks: this task file declares none".into())
        }
        "heuristic" => Ok(Box::new(heuristic::Heuristic::new(setup.subtasks.clone()))),
        "memory" => Ok(Box::new(memory::Memory::new(
            setup.lams.grounding,
            setup.learning.clone(),
        ))),
        other => Err(format!(
            "unknown method '{other}'; methods: {}",
            METHODS.join(", ")
        )),
    }
}
