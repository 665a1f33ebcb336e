//! lams: LLM-driven automatic mode switching for assistive robot teleoperation.
//!
//! Layers, top to bottom: `runtime` (tokio tasks, devices, the arm link) feeds `session` (a
//! pure state machine) with events and performs the effects it returns; `session` uses
//! `core` (plain types and pure functions); `tui` renders a `tui::View` of the session;
//! `store` reads and writes files.

pub mod arm;
pub mod cli;
pub mod core;
pub mod llm;
pub mod report;
pub mod runtime;
pub mod session;
pub mod store;
pub mod study;
pub mod tui;
