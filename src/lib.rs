//! lams: LLM-driven automatic mode switching for assistive robot teleoperation.
//!
//! Layers, top to bottom (each imports only from those below it): `cli` (the sub-commands)
//! uses `runtime` (tokio tasks, devices, the terminal), `tui` (the pure app and rendering),
//! `study` (virtual-time tooling: lockstep, bench, shadow) and `report`; all of them drive
//! `session` (a pure state machine: events in, effects out) and read files through `store`;
//! `session` uses `llm`'s types, `arm`'s commands and `core` (plain types and pure functions).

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
