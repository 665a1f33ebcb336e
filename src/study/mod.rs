//! The offline study tooling, with no tokio: the one synchronous executor (`lockstep`), the
//! simulated participant, the simulated study (`bench`), shadow mode, and study plans.

pub mod bench;
pub mod lockstep;
pub mod participant;
pub mod plan;
pub mod population;
pub mod runner;
pub mod schedule;
pub mod shadow;
