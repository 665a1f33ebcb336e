//! The baselines without a predictor: Manual (a fixed start mode, the D-pad only) and Grouped
//! Mapping (X cycles the study's four fixed modes).

use super::{Method, ModeSwitcher};
use crate::core::{GROUPED_MODES, Mode};

/// No automatic switching: a fixed start mode and the D-pad.
pub struct Manual {
    pub start: Mode,
}

impl ModeSwitcher for Manual {
    fn method(&self) -> Method {
        Method::Manual
    }
    fn start_mode(&self) -> Mode {
        self.start
    }
}

/// Grouped Mapping: X cycles the study's four fixed modes; the D-pad is not used.
#[derive(Default)]
pub struct Grouped {
    index: usize,
}

impl ModeSwitcher for Grouped {
    fn method(&self) -> Method {
        Method::Grouped
    }
    fn start_mode(&self) -> Mode {
        GROUPED_MODES[0]
    }
    fn on_cycle(&mut self, current: &Mode) -> Option<Mode> {
        // Resynchronise if the mode was set from elsewhere.
        if GROUPED_MODES[self.index] != *current
            && let Some(i) = GROUPED_MODES.iter().position(|m| m == current)
        {
            self.index = i;
        }
        self.index = (self.index + 1) % GROUPED_MODES.len();
        Some(GROUPED_MODES[self.index])
    }
}
