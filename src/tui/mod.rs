//! The terminal UI: view state, pure rendering, themes.

pub mod view;
