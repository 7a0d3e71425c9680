//! The bus side of SocketCAN: the bridge's passive monitor of the bus ([`CanMonitor`]: every
//! frame, its timing, the E2E errors, the candump log) and the writer of error frames for
//! fault injection ([`ErrorFrameWriter`]).

use super::*;

/// What the bridge saw on the bus, for the CAN timing report.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BusReport {
    /// Frames received (data frames of any ID).
    pub frames: u64,
    /// CAN error frames (bus errors, error passive, bus-off, ...).
    pub error_frames: u64,
    /// Frames whose E2E CRC did not match.
    pub crc_errors: u64,
    /// Frames whose alive counter did not advance by one.
    pub counter_errors: u64,
    /// Frames missing (from the alive counters and the cycles).
    pub lost_frames: u64,
    /// Cycles (SYNCs) missing.
    pub lost_cycles: u64,
    /// Measured bus load at the nominal bit rates, with worst-case bit stuffing, %.
    pub bus_load_pct: f64,
    /// Times the interface was reported down (bus-off, `ip link set down`).
    // Default: bridge reports written before the key existed lack it.
    #[serde(default)]
    pub bus_down_events: u64,
    /// Seconds between the first and the last frame.
    pub span_s: f64,
    /// The adapter's hardware receive timestamps were used for intervals (else the kernel's
    /// SO_TIMESTAMPNS receive times).
    // Default: bridge reports written before the key existed lack it.
    #[serde(default)]
    pub hw_timestamps: bool,
    /// A keyed run's CAN FD frames on the bus whose MAC was not the run's for their cycle
    /// (forged or replayed), as the listener checked them; `null` where the frames carry no
    /// MAC (classic CAN, a real drive).
    // Default: bridge reports written before the key existed lack it.
    #[serde(default)]
    pub forged_frames: Option<u64>,
}

/// The bridge's passive listener on the bus: every frame, with the kernel's receive time
/// (SO_TIMESTAMPNS), checked with the protocol's E2E rules, counted, and optionally written
/// to a candump log. It never transmits.
#[derive(Debug)]
pub struct CanMonitor {
    sock: CanFdSocket,
    hw_timestamps: bool,
    last_sync_hw: Option<std::time::Duration>,
    iface: String,
    asm: SampleAssembler,
    dec: CommandDecoder,
    cycle: u64,
    report: BusReport,
    bits_time_ns: f64,
    first_ns: Option<u64>,
    last_ns: u64,
    bitrate: u64,
    fd_bitrate: u64,
    log: Option<std::io::BufWriter<std::fs::File>>,
    /// Kernel receive time of the last SYNC and of the last command, realtime ns.
    pub last_sync_rx_ns: u64,
    pub last_command_rx_ns: u64,
    /// SYNC -> command of the same cycle, from the kernel's receive times (the loop's round
    /// trip as the bus sees it).
    pub bus_round_trip: rt::stats::LatencyHistogram,
    /// Samples decoded from the bus since the last [`CanMonitor::take_samples`] (for a run
    /// with no plant emulator, where the bus is the only record of the feedback).
    decoded: Vec<SampleMsg>,
    keep_samples: bool,
    /// The FD frame set, and whether its frames carry a keyed run's MAC.
    fd: bool,
    keyed: bool,
}

impl CanMonitor {
    /// Opens a listener on `iface` for a run of the `present` axes; `log` receives the
    /// candump log.
    pub fn open(
        iface: &str,
        fd: bool,
        present: &[bool; AXES],
        period_ns: u64,
        log: Option<std::fs::File>,
    ) -> Result<Self, LinkError> {
        let sock = open_socket(iface, fd, &[])?;
        let setup = || -> io::Result<()> {
            sock.set_error_filter_accept_all()?;
            sock.set_recv_timestamp(true)?;
            // A listener must not lose frames while it is descheduled: a deep receive queue
            // (8 MiB; forced past rmem_max when we may, else as much as allowed).
            use nix::sys::socket::{setsockopt, sockopt};
            if setsockopt(&sock.as_fd(), sockopt::RcvBufForce, &(8 << 20)).is_err() {
                let _ = setsockopt(&sock.as_fd(), sockopt::RcvBuf, &(8 << 20));
            }
            Ok(())
        };
        setup().map_err(|e| LinkError::Open {
            transport: T,
            detail: format!("{iface}: {e}"),
        })?;
        // Hardware receive timestamps when the adapter has them (not vcan): the intervals
        // between frames are then measured in the adapter's own clock.
        let hw_timestamps = sock.has_hw_timestamps() && {
            use socketcan::timestamp::{
                SOF_TIMESTAMPING_OPT_CMSG, SOF_TIMESTAMPING_RAW_HARDWARE,
                SOF_TIMESTAMPING_RX_HARDWARE,
            };
            sock.set_timestamping(
                SOF_TIMESTAMPING_RX_HARDWARE
                    | SOF_TIMESTAMPING_RAW_HARDWARE
                    | SOF_TIMESTAMPING_OPT_CMSG,
            )
            .is_ok()
        };
        let v = variant(fd);
        Ok(Self {
            sock,
            hw_timestamps,
            last_sync_hw: None,
            iface: iface.to_string(),
            asm: SampleAssembler::new(v, *present, period_ns),
            dec: CommandDecoder::new(v),
            cycle: 0,
            report: BusReport::default(),
            bits_time_ns: 0.0,
            first_ns: None,
            last_ns: 0,
            bitrate: 1_000_000,
            fd_bitrate: 5_000_000,
            log: log.map(std::io::BufWriter::new),
            last_sync_rx_ns: 0,
            last_command_rx_ns: 0,
            bus_round_trip: rt::stats::LatencyHistogram::new(),
            decoded: Vec::with_capacity(4096),
            keep_samples: false,
            fd,
            keyed: false,
        })
    }

    /// Reads a keyed run's FD frames (their MAC checked with `key`: a forged frame on the
    /// bus is counted, `forged` in the receivers' statistics); classic CAN: ignored.
    pub fn with_key(mut self, key: Option<crate::wire::LinkKey>) -> Self {
        self.keyed = key.is_some() && self.fd;
        self.asm = self.asm.clone().with_key(key.clone());
        self.dec = self.dec.clone().with_key(key);
        self
    }

    /// Keep the decoded samples for [`CanMonitor::take_samples`].
    pub fn keep_samples(&mut self, on: bool) {
        self.keep_samples = on;
    }

    /// The samples decoded since the last call, in order.
    pub fn take_samples(&mut self) -> Vec<SampleMsg> {
        std::mem::take(&mut self.decoded)
    }

    /// Reads every frame waiting; returns how many.
    pub fn drain(&mut self) -> Result<usize, LinkError> {
        let mut n = 0;
        loop {
            let (any, stamps) = match self.sock.read_frame_with_timestamps() {
                Ok(x) => x,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(n),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => {
                    self.report.bus_down_events += 1;
                    continue;
                }
                Err(e) => {
                    return Err(LinkError::Receive {
                        transport: T,
                        detail: format!("{}: {e}", self.iface),
                    })
                }
            };
            n += 1;
            let rx_ns = stamps
                .socket
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(0);
            let hw = if self.hw_timestamps { stamps.hw } else { None };
            self.first_ns.get_or_insert(rx_ns);
            self.last_ns = rx_ns;
            match from_socketcan(&any) {
                Some(Ok(f)) => self.on_frame(&f, rx_ns, hw),
                Some(Err(())) => self.report.error_frames += 1,
                None => {}
            }
        }
    }

    fn on_frame(&mut self, f: &Frame, rx_ns: u64, hw: Option<std::time::Duration>) {
        use crate::can::busload::{classic_frame_bits, fd_frame_bits};
        self.report.frames += 1;
        let len = u32::from(f.len);
        self.bits_time_ns += if f.fd {
            let (arb, data) = fd_frame_bits(len);
            // The data phase at the data bit rate only when the frame switched (BRS).
            let data_rate = if f.flags & crate::can::FD_BRS != 0 {
                self.fd_bitrate
            } else {
                self.bitrate
            };
            arb as f64 * 1e9 / self.bitrate as f64 + data as f64 * 1e9 / data_rate as f64
        } else {
            classic_frame_bits(len) as f64 * 1e9 / self.bitrate as f64
        };
        if let Some(log) = self.log.as_mut() {
            let _ = candump_line(log, rx_ns, &self.iface, f);
        }
        if f.id == COMMAND_ID || f.id == FD_COMMAND_ID {
            self.last_command_rx_ns = rx_ns;
            if let Ok(Some(_)) = self.dec.push(f, self.cycle) {
                match (hw, self.last_sync_hw) {
                    (Some(h), Some(sync)) => self
                        .bus_round_trip
                        .record(h.saturating_sub(sync).as_nanos() as u64),
                    _ if self.last_sync_rx_ns != 0 => self
                        .bus_round_trip
                        .record(rx_ns.saturating_sub(self.last_sync_rx_ns)),
                    _ => {}
                }
            }
        } else {
            if f.id == SYNC_ID {
                self.last_sync_rx_ns = rx_ns;
                self.last_sync_hw = hw;
            }
            if let Ok(Some(s)) = self.asm.push(f) {
                self.cycle = s.seq;
                if self.keep_samples {
                    self.decoded.push(s);
                }
            } else if let Some(k) = self.asm.cycle() {
                self.cycle = k;
            }
        }
    }

    /// Error frames and interface-down events seen so far (cheap; for per-period records).
    pub fn error_counts(&self) -> (u64, u64) {
        (self.report.error_frames, self.report.bus_down_events)
    }

    /// The report so far.
    pub fn report(&mut self) -> BusReport {
        if let Some(log) = self.log.as_mut() {
            let _ = log.flush();
        }
        let a = self.asm.stats();
        let d = self.dec.stats();
        let span_ns = self
            .last_ns
            .saturating_sub(self.first_ns.unwrap_or(self.last_ns));
        BusReport {
            crc_errors: a.crc_errors + d.crc_errors,
            counter_errors: a.counter_errors + d.counter_errors,
            lost_frames: a.lost_frames + d.lost_frames,
            lost_cycles: a.lost_cycles,
            bus_load_pct: if span_ns > 0 {
                self.bits_time_ns / span_ns as f64 * 100.0
            } else {
                0.0
            },
            span_s: span_ns as f64 * 1e-9,
            hw_timestamps: self.hw_timestamps,
            forged_frames: self.keyed.then_some(a.forged_frames + d.forged_frames),
            ..self.report
        }
    }
}

/// Writes CAN error frames onto a bus, as a CAN controller reports a protocol error it saw
/// (here: a bit-stuffing error in a data field). For fault injection on vcan, which has no
/// CAN controller of its own: every socket on the interface that accepts error frames (the
/// bridge's monitor does) receives them. What vcan cannot do is destroy the frame being sent
/// (a real bus error makes the transmitter retry); the loop's frames are unaffected.
#[derive(Debug)]
pub struct ErrorFrameWriter {
    sock: socketcan::CanSocket,
    frame: socketcan::CanErrorFrame,
}

/// `linux/can/error.h`: protocol violation, bus error; data[2] the kind, data[3] where.
const CAN_ERR_PROT: u32 = 0x0000_0008;
const CAN_ERR_BUSERROR: u32 = 0x0000_0080;
const CAN_ERR_PROT_STUFF: u8 = 0x04;
const CAN_ERR_PROT_LOC_DATA: u8 = 0x0A;

impl ErrorFrameWriter {
    /// Opens a socket on `iface` for writing error frames.
    pub fn open(iface: &str) -> Result<Self, LinkError> {
        let sock = socketcan::CanSocket::open(iface).map_err(|e| LinkError::Open {
            transport: T,
            detail: open_error(iface, &e),
        })?;
        let frame = socketcan::CanErrorFrame::new_error(
            CAN_ERR_PROT | CAN_ERR_BUSERROR,
            &[0, 0, CAN_ERR_PROT_STUFF, CAN_ERR_PROT_LOC_DATA, 0, 0, 0, 0],
        )
        .map_err(|e| LinkError::Open {
            transport: T,
            detail: format!("error frame: {e}"),
        })?;
        Ok(Self { sock, frame })
    }

    /// Writes one error frame.
    pub fn send(&self) -> Result<(), LinkError> {
        use socketcan::Socket as _;
        self.sock
            .write_frame(&self.frame)
            .map_err(|e| LinkError::Send {
                transport: T,
                detail: format!("error frame: {e}"),
            })
    }
}
