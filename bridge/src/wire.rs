//! Wire types: one [`SampleMsg`] from the plant and one [`CommandMsg`] back, per period.
//!
//! Plain `#[repr(C)]` values with no pointers, so a transport can copy them verbatim into
//! shared memory or scale them into CAN frames. Every value that crosses the link is here;
//! a lockstep run through a link must reproduce the in-process run bit for bit.

/// Number of axes on the wire (A, R, P in this order).
pub const AXES: usize = 3;

/// Feedback of one axis at a sample time: what the controller may see.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisFeedback {
    /// Encoder angle, rad (exact angle when the plant's encoder is off).
    pub angle_rad: f64,
    /// Gyro rate, rad/s (exact rate when the plant's gyro is off).
    pub rate_rad_s: f64,
    /// Raw encoder counts (0 when the encoder is off).
    pub encoder_counts: i64,
    /// Raw gyro reading, LSB (0 when the gyro is off).
    pub gyro_lsb: i64,
    /// Plant status bits of the axis (`plant_emulator::status`).
    pub status: u32,
    /// 1 when the axis exists on this plant, 0 otherwise.
    pub present: u32,
}

/// One sample from the plant, all axes, at `t_k`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SampleMsg {
    /// Sequence number: the sample index k.
    pub seq: u64,
    /// Plant time `t_k = k Ts`, ns.
    pub plant_time_ns: u64,
    /// Monotonic clock when the plant sent it, ns (0 in lockstep simulation).
    pub sent_ns: u64,
    /// Per axis, in wire order.
    pub axes: [AxisFeedback; AXES],
    /// Plant-wide status flags (safe state, ...), see [`SampleMsg::FLAG_SAFE_STATE`].
    pub flags: u32,
    /// Padding, always 0.
    pub reserved: u32,
}

impl SampleMsg {
    /// The plant is in its safe state (zero torque).
    pub const FLAG_SAFE_STATE: u32 = 1 << 0;
}

/// Command of one axis.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisCommand {
    /// Drive demand u, drive units (volts for a voltage drive), before the plant's saturation.
    pub u: f64,
}

/// One command from the controller, answering the sample with the same `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CommandMsg {
    /// Echo of [`SampleMsg::seq`].
    pub seq: u64,
    /// Monotonic clock when the controller received the sample, ns (0 in lockstep simulation).
    pub received_ns: u64,
    /// Monotonic clock when the controller sent this command, ns (0 in lockstep simulation).
    pub sent_ns: u64,
    /// Time the control laws took, ns (0 in lockstep simulation).
    pub compute_ns: u64,
    /// Per axis, in wire order.
    pub axes: [AxisCommand; AXES],
}

impl CommandMsg {
    /// The per-axis demands as an array.
    pub fn u(&self) -> [f64; AXES] {
        [self.axes[0].u, self.axes[1].u, self.axes[2].u]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_fixed_size_and_padding_free() {
        // 8 + 8 + 8 + 8 + 4 + 4 bytes per axis.
        assert_eq!(std::mem::size_of::<AxisFeedback>(), 40);
        assert_eq!(std::mem::size_of::<SampleMsg>(), 24 + 3 * 40 + 8);
        assert_eq!(std::mem::size_of::<CommandMsg>(), 32 + 3 * 8);
    }
}
