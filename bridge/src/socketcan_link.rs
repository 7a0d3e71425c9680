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
    encode_command, encode_sample, CommandDecoder, SampleAssembler, TxCounters,
};
use crate::can::{
    Frame, Variant, COMMAND_ID, FD_COMMAND_ID, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID,
};
use crate::link::{ControllerEnd, LinkError, PlantEnd};
use crate::rt::{monotonic_ns, wait_readable};
use crate::wire::{CommandMsg, SampleMsg, AXES};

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
    let sock = CanFdSocket::open(iface).map_err(|e| LinkError::Open {
        transport: T,
        detail: open_error(iface, &e),
    })?;
    let _ = fd;
    let setup = || -> io::Result<()> {
        sock.set_nonblocking(true)?;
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
        Some(libc::EAFNOSUPPORT) => format!(
            "this kernel has no CAN support (socket(AF_CAN) failed with EAFNOSUPPORT, errno 97); \
             run the CAN tests with `scripts/vcan-in-vm`, which boots a kernel that has vcan, or \
             on a machine where `ip link add dev vcan0 type vcan` works"
        ),
        Some(libc::ENODEV) => format!(
            "no CAN interface `{iface}`: create it with `ip link add dev {iface} type vcan && ip link set up {iface}` \
             (a virtual bus), or bring up the adapter with `ip link set {iface} type can bitrate 1000000 && ip link set up {iface}`"
        ),
        _ => format!("{iface}: {e}"),
    }
}

fn write(sock: &CanFdSocket, f: &Frame) -> Result<(), LinkError> {
    let err = |detail: String| LinkError::Send {
        transport: T,
        detail,
    };
    let id = StandardId::new(f.id as u16).ok_or_else(|| err(format!("bad id {:#x}", f.id)))?;
    let r = if f.fd {
        let frame = CanFdFrame::new(id, f.payload()).ok_or_else(|| err("bad FD frame".into()))?;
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
        CanAnyFrame::Fd(d) => Some(Ok(Frame::new(d.raw_id() & 0x7FF, d.data(), true))),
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

/// Frames the receiving end refused, by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RxErrors {
    pub crc_errors: u64,
    pub counter_errors: u64,
    pub other_errors: u64,
    pub error_frames: u64,
}

impl RxErrors {
    fn count(&mut self, e: &crate::can::CanError) {
        match e {
            crate::can::CanError::Crc { .. } => self.crc_errors += 1,
            crate::can::CanError::Counter { .. } => self.counter_errors += 1,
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
    /// Refused frames.
    pub errors: RxErrors,
}

impl CanPlantEnd {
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
            errors: RxErrors::default(),
        })
    }
}

impl PlantEnd for CanPlantEnd {
    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError> {
        self.expected = sample.seq;
        for f in encode_sample(self.v, sample, &mut self.tx).iter() {
            write(&self.sock, f)?;
        }
        Ok(())
    }

    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError> {
        loop {
            let Some(any) = read_until(&self.sock, deadline_ns)? else {
                return Ok(None);
            };
            match from_socketcan(&any) {
                Some(Ok(f)) => match self.dec.push(&f, self.expected) {
                    Ok(Some(c)) => return Ok(Some(c)),
                    Ok(None) => {}
                    Err(e) => self.errors.count(&e),
                },
                Some(Err(())) => self.errors.error_frames += 1,
                None => {}
            }
        }
    }
}

/// The controller's end on a CAN bus.
#[derive(Debug)]
pub struct CanControllerEnd {
    sock: CanFdSocket,
    v: Variant,
    tx: TxCounters,
    asm: SampleAssembler,
    /// Refused frames.
    pub errors: RxErrors,
}

impl CanControllerEnd {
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
            errors: RxErrors::default(),
        })
    }
}

impl ControllerEnd for CanControllerEnd {
    fn recv_sample(&mut self, deadline_ns: u64) -> Result<Option<SampleMsg>, LinkError> {
        loop {
            let Some(any) = read_until(&self.sock, deadline_ns)? else {
                return Ok(None);
            };
            match from_socketcan(&any) {
                Some(Ok(f)) => match self.asm.push(&f) {
                    Ok(Some(s)) => return Ok(Some(s)),
                    Ok(None) => {}
                    Err(e) => self.errors.count(&e),
                },
                Some(Err(())) => self.errors.error_frames += 1,
                None => {}
            }
        }
    }

    fn send_command(&mut self, command: &CommandMsg) -> Result<(), LinkError> {
        let f = encode_command(self.v, command, &mut self.tx);
        write(&self.sock, &f)
    }
}

/// Writes frames in candump's log format, `(sec.usec) iface ID#DATA` (`ID##F` + data for CAN
/// FD, F the flags nibble), which can-utils (`canplayer`, `log2asc`) and cantools read.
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
        // BRS set on the variant's FD frames.
        write!(out, "#1")?;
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
