//! The terminal UI: the app's state and keys, pure rendering of the session's view, themes.
//! Both screens of a session draw with it: the participant's terminal and the experimenter's
//! consoles.

pub mod app;
mod help;
pub mod keyboard;
pub mod keymap;
mod layout;
mod mode_map;
mod panels;
pub mod questionnaire;
mod render;
pub mod rule_editor;
pub mod setup_form;
pub mod study_screen;
pub mod theme;

pub use render::{FULL_SIZE, MIN_SIZE, render, render_waiting};
pub use theme::{Palette, Theme, ThemeError};
