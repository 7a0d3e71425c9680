//! The CAN frame protocol between the plant (or the real gimbal's drives and sensors) and the
//! controller: the frame set, its E2E protection, its DBC description and its bus load.
//!
//! Per 1 ms cycle k, classic CAN (see `docs/protocol.md`):
//!
//! | frame      | ID            | DLC | sender     |
//! |------------|---------------|-----|------------|
//! | SYNC       | 0x080         | 1   | cycle master (plant emulator; controller on the bench) |
//! | feedback A | 0x181         | 8   | plant (node 1) |
//! | feedback R | 0x182         | 8   | plant (node 2) |
//! | feedback P | 0x183         | 8   | plant (node 3) |
//! | command    | 0x201         | 8   | controller |
//!
//! The CAN FD variant sends SYNC (classic), one 32-byte feedback frame 0x180 holding all axes
//! and one 16-byte command frame 0x200.
//!
//! [`protocol`] encodes and decodes the frames, [`dbc`] writes the DBC file of the frame set
//! and [`busload`] computes the worst-case frame lengths, the bus load and the response times.
//! The [`Frame`] type is plain data: no socket dependency here.

pub mod busload;
pub mod dbc;
pub mod protocol;

use serde::{Deserialize, Serialize};

/// The CAN flavour of the frame set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// Classic CAN, 8-byte frames, 1 Mbit/s: SYNC, three feedback frames, one command frame.
    Classic,
    /// CAN FD, 1 Mbit/s arbitration and 5 Mbit/s data: SYNC, one 32-byte feedback frame, one
    /// 16-byte command frame.
    Fd,
}

impl Variant {
    /// The name used in files and on the command line (`classic`, `fd`).
    pub fn name(self) -> &'static str {
        match self {
            Variant::Classic => "classic",
            Variant::Fd => "fd",
        }
    }
}

/// COB-ID of the SYNC frame (both variants).
pub const SYNC_ID: u32 = 0x080;
/// IDs of the classic feedback frames of axes A, R, P (TPDO1 of nodes 1..3).
pub const FEEDBACK_IDS: [u32; 3] = [0x181, 0x182, 0x183];
/// ID of the classic command frame (RPDO1 of node 1).
pub const COMMAND_ID: u32 = 0x201;
/// ID of the CAN FD feedback frame (all axes).
pub const FD_FEEDBACK_ID: u32 = 0x180;
/// ID of the CAN FD command frame.
pub const FD_COMMAND_ID: u32 = 0x200;

/// One CAN or CAN FD frame, 11-bit identifier, as plain data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// The 11-bit identifier.
    pub id: u32,
    /// Payload length, bytes (0..=8 classic; an FD length 0..=8, 12, 16, 20, 24, 32, 48, 64).
    pub len: u8,
    /// Payload; bytes past `len` are 0.
    pub data: [u8; 64],
    /// A CAN FD frame (FDF set; the variant's FD frames also set BRS).
    pub fd: bool,
    /// The CAN FD flags as sent or received (`linux/can.h`: [`FD_BRS`] 0x01, ESI 0x02, FDF
    /// 0x04, as the kernel reports them); 0 for a classic frame. candump prints them after
    /// `##`.
    pub flags: u8,
}

/// CAN FD flag: bit-rate switch (the data phase at the data bit rate).
pub const FD_BRS: u8 = 0x01;

impl Default for Frame {
    fn default() -> Self {
        Self {
            id: 0,
            len: 0,
            data: [0; 64],
            fd: false,
            flags: 0,
        }
    }
}

impl Frame {
    /// A frame with a copy of `payload` (at most 64 bytes; longer is cut); an FD frame has
    /// BRS set (the protocol's FD frames switch to the data bit rate).
    pub fn new(id: u32, payload: &[u8], fd: bool) -> Self {
        let n = payload.len().min(64);
        let mut data = [0; 64];
        data[..n].copy_from_slice(&payload[..n]);
        Self {
            id,
            len: n as u8,
            data,
            fd,
            flags: if fd { FD_BRS } else { 0 },
        }
    }

    /// The frame with FD flags `flags` (as received, or BRS cleared for a bus without
    /// bit-rate switching).
    pub fn with_flags(mut self, flags: u8) -> Self {
        self.flags = if self.fd { flags } else { 0 };
        self
    }

    /// The `len` payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len).min(64)]
    }
}

/// Why a received frame was not used. Every variant names the frame's identifier.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CanError {
    /// The E2E CRC-8 over the Data ID and the payload does not match byte 0.
    #[error("frame {id:#05x}: CRC mismatch (computed {computed:#04x}, received {received:#04x})")]
    Crc { id: u32, computed: u8, received: u8 },
    /// The alive counter did not advance by one (a repeated frame, or a repeated SYNC counter).
    #[error("frame {id:#05x}: alive counter jump (expected {expected}, got {got})")]
    Counter { id: u32, expected: u32, got: u32 },
    /// The frame's length is not the protocol's.
    #[error("frame {id:#05x}: wrong length {len} (expected {expected})")]
    Length { id: u32, len: u8, expected: u8 },
    /// An identifier that is not in the frame set (or an axis that is not configured).
    #[error("frame {id:#05x}: unknown identifier")]
    UnknownId { id: u32 },
    /// A field holds a value the protocol never sends (alive counter 15, a present mask that
    /// differs from the configured axes).
    #[error("frame {id:#05x}: {field} out of range ({value})")]
    OutOfRange {
        id: u32,
        field: &'static str,
        value: i64,
    },
    /// The command answers another cycle than the one the plant waits for: its echo (the
    /// cycle's low bits) differs, or its CRC over the full cycle fits an earlier cycle (a late
    /// command), or it fits an earlier cycle as well as this one (ambiguous, refused).
    /// `expected` and `got` are the echo fields (`k mod 16` classic, `k mod 2^20` FD).
    #[error("frame {id:#05x}: echo mismatch (expected {expected}, got {got})")]
    Echo { id: u32, expected: u32, got: u32 },
    /// A CAN FD frame whose MAC is not the run's key's for its cycle (keyed ends only): not
    /// from the run's processes, or replayed from another cycle. Never used.
    #[error("frame {id:#05x}: MAC not the run's (forged or replayed)")]
    Forged { id: u32 },
}

impl CanError {
    /// The identifier of the frame concerned.
    pub fn id(&self) -> u32 {
        match *self {
            CanError::Crc { id, .. }
            | CanError::Counter { id, .. }
            | CanError::Length { id, .. }
            | CanError::UnknownId { id }
            | CanError::OutOfRange { id, .. }
            | CanError::Echo { id, .. }
            | CanError::Forged { id } => id,
        }
    }
}
