//! The simulation, with no tokio: the one synchronous executor of a session in virtual time
//! (`lockstep`), the simulated participant and the population it is drawn from, the simulated
//! study (`bench`), and the replay of session logs through other methods (`shadow`).

pub mod bench;
pub mod lockstep;
pub mod participant;
pub mod population;
pub mod shadow;
