//! The SocketCAN transport: the frame protocol of [`crate::can`] on a Linux CAN interface
//! (`vcan0` in CI, a real `can0` on the bench), classic CAN or CAN FD.
//!
//! Every frame's CRC and alive counter are checked on receipt; a corrupted, missing, repeated
//! or late frame is counted and never used. Waits are `ppoll` on the socket with the absolute
//! deadline, like the iceoryx2 link.
//!
//! Where the kernel has no CAN (`socket(AF_CAN)` fails with EAFNOSUPPORT) opening says so and
//! points to `scripts/vcan-in-vm`, which runs the CAN tests in a throwaway VM that has vcan.

use std::io::{self, Write};
use std::os::fd::{AsFd, AsRawFd};

use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, CanFilter, EmbeddedFrame, Frame as _,
    Socket, SocketOptions, StandardId,
};

use crate::can::protocol::{
    advance_cycle, encode_command, encode_sample, seal_fd_frame, sync_counter, sync_frame,
    CommandDecoder, SampleAssembler, TxCounters,
};
use crate::can::{
    Frame, Variant, COMMAND_ID, FD_COMMAND_ID, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID,
};
use crate::link::{ControllerEnd, LinkError, PlantEnd};
use crate::wire::{CommandMsg, LinkKey, SampleMsg, AXES};
use rt::{monotonic_ns, wait_readable};

const T: &str = "socketcan";

fn variant(fd: bool) -> Variant {
    if fd {
        Variant::Fd
    } else {
        Variant::Classic
    }
}

/// Opens a raw CAN socket on `iface` (FD frames enabled when `fd`), non-blocking, with the
/// given receive filters.
pub fn open_socket(iface: &str, fd: bool, ids: &[u32]) -> Result<CanFdSocket, LinkError> {
    // Read the BRS setting now, not at the first frame in the loop (the environment lock).
    let _ = fd_brs();
    let sock = CanFdSocket::open(iface).map_err(|e| LinkError::Open {
        transport: T,
        detail: open_error(iface, &e),
    })?;
    let _ = fd;
    let setup = || -> io::Result<()> {
        sock.set_nonblocking(true)?;
        // Deep queues both ways: a process descheduled for tens of ms (host stalls on these
        // VMs) must find every frame of those periods waiting, and never drop one it sends.
        use nix::sys::socket::{setsockopt, sockopt};
        if setsockopt(&sock.as_fd(), sockopt::RcvBufForce, &(4 << 20)).is_err() {
            let _ = setsockopt(&sock.as_fd(), sockopt::RcvBuf, &(4 << 20));
        }
        if setsockopt(&sock.as_fd(), sockopt::SndBufForce, &(1 << 20)).is_err() {
            let _ = setsockopt(&sock.as_fd(), sockopt::SndBuf, &(1 << 20));
        }
        if !ids.is_empty() {
            let filters: Vec<CanFilter> = ids.iter().map(|&id| CanFilter::new(id, 0x7FF)).collect();
            sock.set_filters(&filters)?;
        }
        Ok(())
    };
    setup().map_err(|e| LinkError::Open {
        transport: T,
        detail: format!("{iface}: {e}"),
    })?;
    Ok(sock)
}

/// Whether this kernel has CAN sockets at all: `socket(AF_CAN, SOCK_RAW, CAN_RAW)` fails with
/// EAFNOSUPPORT (errno 97) on a kernel built without CAN.
pub fn kernel_has_can() -> Result<(), io::Error> {
    use nix::sys::socket::{socket, AddressFamily, SockFlag, SockProtocol, SockType};
    socket(
        AddressFamily::Can,
        SockType::Raw,
        SockFlag::SOCK_CLOEXEC,
        SockProtocol::CanRaw,
    )
    .map(drop)
    .map_err(io::Error::from)
}

/// A clear message for a socket that cannot be opened.
pub fn open_error(iface: &str, e: &io::Error) -> String {
    // socketcan resolves the interface before it creates the socket: on a kernel without
    // CAN that is ENODEV too, so ask the kernel about AF_CAN first.
    let e = match kernel_has_can() {
        Err(no_can) => no_can,
        Ok(()) => io::Error::from_raw_os_error(e.raw_os_error().unwrap_or(0)),
    };
    match e.raw_os_error() {
        Some(libc::EAFNOSUPPORT) => "this kernel has no CAN support (socket(AF_CAN) failed with \
             EAFNOSUPPORT, errno 97); run the CAN tests with `scripts/vcan-in-vm`, which boots a \
             kernel that has vcan, or on a machine where `ip link add dev vcan0 type vcan` works"
            .to_string(),
        Some(libc::ENODEV) => format!(
            "no CAN interface `{iface}`: create it with `ip link add dev {iface} type vcan && ip link set up {iface}` \
             (a virtual bus), or bring up the adapter with `ip link set {iface} type can bitrate 1000000 && ip link set up {iface}`"
        ),
        _ => format!("{iface}: {e}"),
    }
}

/// The environment variable that turns bit-rate switching off: `HIL_CAN_FD_NO_BRS=1` sends
/// the FD frames without BRS (the data phase at the nominal bit rate), for a bus or adapter
/// that has no data bit rate configured. Children inherit it from `hil run` / `hil soak`.
pub const NO_BRS_ENV: &str = "HIL_CAN_FD_NO_BRS";

/// Whether FD frames are sent with BRS (unless [`NO_BRS_ENV`] is set to something other than
/// `0` or empty); read once per process.
pub fn fd_brs() -> bool {
    static BRS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *BRS.get_or_init(|| std::env::var(NO_BRS_ENV).map_or(true, |v| v.is_empty() || v == "0"))
}

fn write(sock: &CanFdSocket, f: &Frame) -> Result<(), LinkError> {
    let err = |detail: String| LinkError::Send {
        transport: T,
        detail,
    };
    let id = StandardId::new(f.id as u16).ok_or_else(|| err(format!("bad id {:#x}", f.id)))?;
    let r = if f.fd {
        // The frame's own flags (BRS unless it was cleared): what goes on the bus is what
        // the frame says, and what bus.log then records.
        let sent = if fd_brs() {
            f.flags
        } else {
            f.flags & !crate::can::FD_BRS
        };
        let flags = socketcan::id::FdFlags::from_bits_truncate(sent);
        let frame = CanFdFrame::with_flags(id, f.payload(), flags)
            .ok_or_else(|| err("bad FD frame".into()))?;
        sock.write_frame_insist(&frame)
    } else {
        let frame = CanDataFrame::new(id, f.payload()).ok_or_else(|| err("bad frame".into()))?;
        sock.write_frame_insist(&frame)
    };
    r.map_err(|e| err(format!("{e}")))
}

/// Converts a received frame; `None` for remote frames. Error frames are `Err(())`.
pub fn from_socketcan(any: &CanAnyFrame) -> Option<Result<Frame, ()>> {
    match any {
        CanAnyFrame::Normal(d) => Some(Ok(Frame::new(d.raw_id() & 0x7FF, d.data(), false))),
        CanAnyFrame::Fd(d) => Some(Ok(
            Frame::new(d.raw_id() & 0x7FF, d.data(), true).with_flags(d.flags().bits() & 0x0F)
        )),
        CanAnyFrame::Error(_) => Some(Err(())),
        CanAnyFrame::Remote(_) => None,
    }
}

/// Reads the next frame, waiting until `deadline_ns`; `None` on timeout.
fn read_until(sock: &CanFdSocket, deadline_ns: u64) -> Result<Option<CanAnyFrame>, LinkError> {
    let err = |e: io::Error| LinkError::Receive {
        transport: T,
        detail: format!("{e}"),
    };
    loop {
        match sock.read_frame() {
            Ok(f) => return Ok(Some(f)),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            // The interface went down (a bus-off, `ip link set down`): reported once per
            // socket; wait for it to come back like for a quiet bus.
            Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => {}
            Err(e) => return Err(err(e)),
        }
        if monotonic_ns() >= deadline_ns {
            return Ok(None);
        }
        if !wait_readable(sock.as_fd(), deadline_ns).map_err(err)? {
            return Ok(None);
        }
    }
}

/// The next data frame (classic or FD) received until `deadline_ns`, counting error frames
/// and skipping remote frames; `None` on timeout.
fn next_data_frame(
    sock: &CanFdSocket,
    deadline_ns: u64,
    errors: &mut RxErrors,
) -> Result<Option<Frame>, LinkError> {
    while let Some(any) = read_until(sock, deadline_ns)? {
        match from_socketcan(&any) {
            Some(Ok(f)) => return Ok(Some(f)),
            Some(Err(())) => errors.error_frames += 1,
            None => {}
        }
    }
    Ok(None)
}

/// One frame of a raw socket opened with [`open_socket`]: the next data frame until
/// `deadline_ns` (`None` on timeout), and sending one. For tools and tests that speak the
/// bus directly (a forger without the key in `hil/tests/can.rs`); the link ends use the same.
pub fn read_frame(sock: &CanFdSocket, deadline_ns: u64) -> Result<Option<Frame>, LinkError> {
    next_data_frame(sock, deadline_ns, &mut RxErrors::default())
}

/// See [`read_frame`].
pub fn write_frame(sock: &CanFdSocket, f: &Frame) -> Result<(), LinkError> {
    write(sock, f)
}

/// Frames the receiving end refused, by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RxErrors {
    pub crc_errors: u64,
    pub counter_errors: u64,
    pub other_errors: u64,
    pub error_frames: u64,
    /// Keyed FD frames whose MAC was not the run's (forged or replayed).
    pub forged: u64,
}

impl RxErrors {
    fn count(&mut self, e: &crate::can::CanError) {
        match e {
            crate::can::CanError::Crc { .. } => self.crc_errors += 1,
            crate::can::CanError::Counter { .. } => self.counter_errors += 1,
            crate::can::CanError::Forged { .. } => self.forged += 1,
            _ => self.other_errors += 1,
        }
    }
}

/// The plant's end on a CAN bus: it is the cycle master (SYNC, then the feedback frames).
#[derive(Debug)]
pub struct CanPlantEnd {
    sock: CanFdSocket,
    v: Variant,
    tx: TxCounters,
    dec: CommandDecoder,
    expected: u64,
    /// A keyed run's key: the FD feedback frames carry its MAC, the commands must.
    key: Option<LinkKey>,
    /// Refused frames.
    pub errors: RxErrors,
}

impl CanPlantEnd {
    /// Seals the FD feedback frames with `key`'s MAC and refuses commands without it (a keyed
    /// run over CAN FD, docs/protocol.md; classic CAN has no room: ignored there).
    pub fn with_key(mut self, key: Option<LinkKey>) -> Self {
        self.key = key.filter(|_| self.v == Variant::Fd);
        self.dec = CommandDecoder::new(self.v).with_key(self.key.clone());
        self
    }

    /// Opens the plant's end on `iface`.
    pub fn open(iface: &str, fd: bool, present: &[bool; AXES]) -> Result<Self, LinkError> {
        let _ = present;
        let v = variant(fd);
        let id = if fd { FD_COMMAND_ID } else { COMMAND_ID };
        Ok(Self {
            sock: open_socket(iface, fd, &[id])?,
            v,
            tx: TxCounters::default(),
            dec: CommandDecoder::new(v),
            expected: 0,
            key: None,
            errors: RxErrors::default(),
        })
    }
}

impl PlantEnd for CanPlantEnd {
    fn forged(&self) -> u64 {
        self.dec.stats().forged_frames
    }

    fn field_saturations(&self) -> Option<crate::can::protocol::FieldSaturations> {
        Some(self.tx.saturations)
    }

    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError> {
        self.expected = sample.seq;
        for f in encode_sample(self.v, sample, &mut self.tx).iter() {
            match &self.key {
                Some(key) if f.id == FD_FEEDBACK_ID => {
                    let mut f = *f;
                    seal_fd_frame(key, &mut f, sample.seq);
                    write(&self.sock, &f)?;
                }
                _ => write(&self.sock, f)?,
            }
        }
        Ok(())
    }

    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError> {
        while let Some(f) = next_data_frame(&self.sock, deadline_ns, &mut self.errors)? {
            match self.dec.push(&f, self.expected) {
                Ok(Some(c)) => return Ok(Some(c)),
                Ok(None) => {}
                Err(e) => self.errors.count(&e),
            }
        }
        Ok(None)
    }
}

/// The plant's end as a drive on a bus whose cycle master is the controller (the bench's
/// arrangement, rehearsed on vcan with `hil drive-emulator`): it waits for SYNC, answers
/// with the feedback frames of that cycle (no SYNC of its own), then takes the command.
#[derive(Debug)]
pub struct CanDriveEnd {
    sock: CanFdSocket,
    v: Variant,
    tx: TxCounters,
    dec: CommandDecoder,
    expected: u64,
    /// (cycle, counter) of the last SYNC.
    sync: Option<(u64, u32)>,
    /// A SYNC that arrived while a command was awaited: (cycle, seen at).
    pending: Option<(u64, u64)>,
    /// Refused frames.
    pub errors: RxErrors,
}

impl CanDriveEnd {
    /// Opens the drive's end on `iface`.
    pub fn open(iface: &str, fd: bool) -> Result<Self, LinkError> {
        let v = variant(fd);
        let id = if fd { FD_COMMAND_ID } else { COMMAND_ID };
        Ok(Self {
            sock: open_socket(iface, fd, &[id, SYNC_ID])?,
            v,
            tx: TxCounters::default(),
            dec: CommandDecoder::new(v),
            expected: 0,
            sync: None,
            pending: None,
            errors: RxErrors::default(),
        })
    }

    /// The cycle index of a SYNC counter: the first SYNC is its own counter, later ones
    /// advance by the counter's difference modulo 2^32 (`None`: a repeated SYNC or one from
    /// the past, ignored).
    fn on_sync(&mut self, counter: u32) -> Option<u64> {
        let k = advance_cycle(self.sync, counter)?;
        self.sync = Some((k, counter));
        Some(k)
    }
}

impl PlantEnd for CanDriveEnd {
    fn field_saturations(&self) -> Option<crate::can::protocol::FieldSaturations> {
        Some(self.tx.saturations)
    }

    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError> {
        self.expected = sample.seq;
        for f in encode_sample(self.v, sample, &mut self.tx)
            .iter()
            .filter(|f| f.id != SYNC_ID)
        {
            write(&self.sock, f)?;
        }
        Ok(())
    }

    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError> {
        while let Some(f) = next_data_frame(&self.sock, deadline_ns, &mut self.errors)? {
            if let Some(c) = sync_counter(&f) {
                // The next cycle started: no command will come for this one.
                if let Some(k) = self.on_sync(c) {
                    self.pending = Some((k, monotonic_ns()));
                    return Ok(None);
                }
                continue;
            }
            match self.dec.push(&f, self.expected) {
                Ok(Some(c)) => return Ok(Some(c)),
                Ok(None) => {}
                Err(e) => self.errors.count(&e),
            }
        }
        Ok(None)
    }

    fn is_cycle_slave(&self) -> bool {
        true
    }

    fn wait_cycle(&mut self, deadline_ns: u64) -> Result<Option<(u64, u64)>, LinkError> {
        if let Some(p) = self.pending.take() {
            return Ok(Some(p));
        }
        while let Some(f) = next_data_frame(&self.sock, deadline_ns, &mut self.errors)? {
            if let Some(c) = sync_counter(&f) {
                if let Some(k) = self.on_sync(c) {
                    return Ok(Some((k, monotonic_ns())));
                }
            }
        }
        Ok(None)
    }
}

/// The controller's end on a CAN bus.
#[derive(Debug)]
pub struct CanControllerEnd {
    sock: CanFdSocket,
    v: Variant,
    tx: TxCounters,
    asm: SampleAssembler,
    /// A keyed run's key: the FD commands carry its MAC, the feedback frames must.
    key: Option<LinkKey>,
    /// Refused frames.
    pub errors: RxErrors,
}

impl CanControllerEnd {
    /// Seals the FD commands with `key`'s MAC and refuses feedback frames without it (a keyed
    /// run over CAN FD; classic CAN has no room: ignored there).
    pub fn with_key(mut self, key: Option<LinkKey>) -> Self {
        self.key = key.filter(|_| self.v == Variant::Fd);
        self.asm = self.asm.with_key(self.key.clone());
        self
    }

    /// Opens the controller's end on `iface` for a plant with the `present` axes.
    pub fn open(
        iface: &str,
        fd: bool,
        present: &[bool; AXES],
        period_ns: u64,
    ) -> Result<Self, LinkError> {
        let v = variant(fd);
        let mut ids = vec![SYNC_ID];
        if fd {
            ids.push(FD_FEEDBACK_ID);
        } else {
            ids.extend(FEEDBACK_IDS);
        }
        Ok(Self {
            sock: open_socket(iface, fd, &ids)?,
            v,
            tx: TxCounters::default(),
            asm: SampleAssembler::new(v, *present, period_ns),
            key: None,
            errors: RxErrors::default(),
        })
    }
}

impl ControllerEnd for CanControllerEnd {
    fn forged(&self) -> u64 {
        self.asm.stats().forged_frames
    }

    fn field_saturations(&self) -> Option<crate::can::protocol::FieldSaturations> {
        Some(self.tx.saturations)
    }

    fn recv_sample(&mut self, deadline_ns: u64) -> Result<Option<SampleMsg>, LinkError> {
        while let Some(f) = next_data_frame(&self.sock, deadline_ns, &mut self.errors)? {
            match self.asm.push(&f) {
                Ok(Some(s)) => return Ok(Some(s)),
                Ok(None) => {}
                Err(e) => self.errors.count(&e),
            }
        }
        Ok(None)
    }

    fn send_command(&mut self, command: &CommandMsg) -> Result<(), LinkError> {
        let mut f = encode_command(self.v, command, &mut self.tx);
        if let Some(key) = &self.key {
            seal_fd_frame(key, &mut f, command.seq);
        }
        write(&self.sock, &f)
    }
}

impl CanControllerEnd {
    /// Sends SYNC for cycle `k`: the controller is the cycle master when the bus has no plant
    /// emulator (the bench).
    pub fn send_sync(&mut self, k: u64) -> Result<(), LinkError> {
        let f = sync_frame(k);
        write(&self.sock, &f)?;
        // The socket does not receive its own frames: open the cycle in the assembler here.
        let _ = self.asm.push(&f);
        Ok(())
    }
}

/// Writes frames in candump's log format, `(sec.usec) iface ID#DATA` (`ID##F` + data for CAN
/// FD, F the frame's flags nibble as received, as `candump -L` prints it), which can-utils
/// (`canplayer`, `log2asc`) and cantools read.
pub fn candump_line(
    out: &mut impl Write,
    realtime_ns: u64,
    iface: &str,
    f: &Frame,
) -> io::Result<()> {
    write!(
        out,
        "({}.{:06}) {iface} {:03X}#",
        realtime_ns / 1_000_000_000,
        (realtime_ns % 1_000_000_000) / 1_000,
        f.id
    )?;
    if f.fd {
        write!(out, "#{:X}", f.flags & 0x0F)?;
    }
    for b in f.payload() {
        write!(out, "{b:02X}")?;
    }
    writeln!(out)
}

/// The raw descriptor, for callers that multiplex several sockets.
pub fn raw_fd(sock: &CanFdSocket) -> i32 {
    sock.as_raw_fd()
}

/// What the SocketCAN link delivers of a sample (for the conformance suite and the docs):
/// the seq, `t_k = seq period_ns`, per present axis the counts and LSB, the angle and rate
/// decoded from them, the three status bits, and the safe-state flag; no timestamps.
pub fn delivered_sample(sent: &SampleMsg, period_ns: u64) -> SampleMsg {
    use crate::can::protocol::{Q_ENC_RAD, Q_GYRO_RAD};
    let mut s = SampleMsg {
        seq: sent.seq,
        plant_time_ns: sent.seq * period_ns,
        flags: sent.flags & SampleMsg::FLAG_SAFE_STATE,
        ..SampleMsg::default()
    };
    for (out, a) in s.axes.iter_mut().zip(sent.axes.iter()) {
        if a.present == 1 {
            *out = crate::wire::AxisFeedback {
                angle_rad: a.encoder_counts as f64 * Q_ENC_RAD,
                rate_rad_s: a.gyro_lsb as f64 * Q_GYRO_RAD,
                encoder_counts: a.encoder_counts,
                gyro_lsb: a.gyro_lsb,
                status: a.status & 0x7,
                present: 1,
            };
        }
    }
    s.seal();
    s
}

/// What the SocketCAN link delivers of a command: the seq (from the echo), the demands as
/// the frame scales them; no timestamps, no counters.
pub fn delivered_command(v: Variant, sent: &CommandMsg) -> CommandMsg {
    let q = crate::can::protocol::quantize_command(v, sent);
    let mut c = CommandMsg {
        seq: sent.seq,
        axes: q.axes,
        ..CommandMsg::default()
    };
    c.seal();
    c
}

mod bus;

pub use bus::{BusReport, CanMonitor, ErrorFrameWriter};

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::id::FdFlags;

    fn line(f: &Frame) -> String {
        let mut out = Vec::new();
        candump_line(&mut out, 1_500_000_000_123_456_789, "vcan0", f).unwrap();
        String::from_utf8(out).unwrap()
    }

    /// Issue 10, item 6: bus.log records the flags the frame really had (the old code wrote
    /// `##1` for every FD frame, while the frames went out without BRS).
    #[test]
    fn the_log_writes_the_received_fd_flags() {
        let id = StandardId::new(0x200).unwrap();
        for (flags, nibble) in [
            (FdFlags::BRS, "1"),
            (FdFlags::empty(), "0"),
            (FdFlags::BRS | FdFlags::ESI, "3"),
        ] {
            let any = CanAnyFrame::Fd(CanFdFrame::with_flags(id, &[0xab; 16], flags).unwrap());
            let f = from_socketcan(&any).unwrap().unwrap();
            assert!(f.fd);
            // The kernel's FDF bit (0x04) is reported as candump does, when present.
            let got = line(&f);
            let n = format!("{:X}", f.flags & 0x0F);
            assert!(
                got.starts_with(&format!("(1500000000.123456) vcan0 200##{n}AB")),
                "{got}"
            );
            assert_eq!(f.flags & 0x03, u8::from_str_radix(nibble, 16).unwrap());
        }
        let classic = Frame::new(0x80, &[1, 0, 0, 0], false);
        assert_eq!(line(&classic), "(1500000000.123456) vcan0 080#01000000\n");
    }

    /// The protocol's FD frames are sent with BRS set.
    #[test]
    fn fd_frames_carry_brs() {
        let f = Frame::new(0x180, &[0; 32], true);
        assert_eq!(f.flags, crate::can::FD_BRS);
        assert_eq!(Frame::new(0x181, &[0; 8], false).flags, 0);
        assert!(fd_brs(), "{NO_BRS_ENV} is not set in the tests");
    }
}
