//! The terminal UI: view state, pure rendering, themes.

mod help;
mod mode_map;
pub mod questionnaire;
mod render;
pub mod rule_editor;
pub mod setup_form;
pub mod study_screen;
pub mod theme;
pub mod view;

pub use render::{FULL_SIZE, MIN_SIZE, render};
pub use theme::{Palette, Theme, ThemeError};
