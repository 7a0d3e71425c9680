//! The control laws of the reference spec and the reference trajectories.
//!
//! Pure: a law is a plain state struct with a `step` over one 1 ms sample; no clock, no I/O.
//! The same code runs in the lockstep simulation, in the real-time controller process and in
//! the tests.

pub mod law;
pub mod params;
pub mod reference;

pub use law::{sgn, sig, sliding_variable, switching_gain, Law, LawInput, LawOutput, LawTerms};
pub use params::*;
pub use reference::{RefSample, Reference, StepPlateau};
