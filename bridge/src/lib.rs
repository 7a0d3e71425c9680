//! The bridge between the plant emulator and the controller: the wire types both sides
//! exchange every period and, in later stages, the links that carry them and the timing
//! statistics. It knows neither the physics nor the control laws: it moves plain numbers.

pub mod wire;

pub use wire::{AxisCommand, AxisFeedback, CommandMsg, SampleMsg, AXES};
