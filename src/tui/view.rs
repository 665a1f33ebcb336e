//! The view model now lives with the session that builds it (`session::view`); this path
//! stays until the screen's modules import it from there.

pub use crate::session::view::*;
