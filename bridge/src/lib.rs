//! The bridge between the plant emulator and the controller: the wire types both sides
//! exchange every period, the [`link`] abstraction and its transports ([`ipc`]: iceoryx2),
//! real-time utilities and the timing statistics. It knows neither the physics nor the
//! control laws: it moves and measures plain numbers.

pub mod can;
pub mod ipc;
pub mod link;
pub mod noise;
pub mod rt;
pub mod socketcan_link;
pub mod stats;
pub mod wire;

pub use wire::{AxisCommand, AxisFeedback, CommandMsg, SampleMsg, AXES};
