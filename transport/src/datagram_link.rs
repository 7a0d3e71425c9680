//! The datagram transport: one message per datagram, as [`crate::codec`] writes it, over a
//! Unix datagram socket pair ([`unix_pair`]) or two UDP sockets on 127.0.0.1 connected to
//! each other ([`udp_loopback_pair`]).
//!
//! The sockets are non-blocking: a send never waits (a full socket buffer is a
//! [`LinkError::Send`]), and a receive first tries the socket, then waits for it to become
//! readable with `ppoll` until the absolute deadline ([`rt::wait_readable`]: precise to
//! about 80 us, where a socket receive timeout rounds to 4 ms), then tries again. A datagram of
//! the wrong length is a [`LinkError::Receive`] naming its length, never a silent truncation.
//! After construction nothing allocates: each end owns its buffers.
//!
//! Either end may be moved to another thread; the two ends of one pair are independent.

use std::io;
use std::net::UdpSocket;
use std::os::fd::{AsFd, BorrowedFd};
use std::os::unix::net::UnixDatagram;

use crate::codec::{
    decode_command, decode_sample, encode_command, encode_sample, COMMAND_BYTES, SAMPLE_BYTES,
};
use crate::link::{ControllerEnd, LinkError, PlantEnd};
use crate::wire::{CommandMsg, SampleMsg};
use rt::{monotonic_ns, wait_readable};

/// The transport name of a Unix datagram pair, in errors (and in `hil bench link`'s report).
pub const UNIX_DATAGRAM: &str = "unix_datagram";
/// The transport name of a UDP pair on the loopback interface.
pub const UDP_LOOPBACK: &str = "udp_loopback";

/// Larger than either message, so a wrong-sized datagram shows as a wrong length, not a
/// silent truncation.
const SCRATCH_BYTES: usize = 256;

/// A connected datagram socket: the two kinds this transport runs on.
#[derive(Debug)]
pub enum DatagramSocket {
    /// A connected Unix datagram socket (one of a `socketpair`).
    Unix(UnixDatagram),
    /// A UDP socket connected to its peer.
    Udp(UdpSocket),
}

impl From<UnixDatagram> for DatagramSocket {
    fn from(s: UnixDatagram) -> Self {
        DatagramSocket::Unix(s)
    }
}

impl From<UdpSocket> for DatagramSocket {
    fn from(s: UdpSocket) -> Self {
        DatagramSocket::Udp(s)
    }
}

impl DatagramSocket {
    fn send(&self, b: &[u8]) -> io::Result<usize> {
        match self {
            DatagramSocket::Unix(s) => s.send(b),
            DatagramSocket::Udp(s) => s.send(b),
        }
    }
    fn recv(&self, b: &mut [u8]) -> io::Result<usize> {
        match self {
            DatagramSocket::Unix(s) => s.recv(b),
            DatagramSocket::Udp(s) => s.recv(b),
        }
    }
    fn set_nonblocking(&self) -> io::Result<()> {
        match self {
            DatagramSocket::Unix(s) => s.set_nonblocking(true),
            DatagramSocket::Udp(s) => s.set_nonblocking(true),
        }
    }
    fn fd(&self) -> BorrowedFd<'_> {
        match self {
            DatagramSocket::Unix(s) => s.as_fd(),
            DatagramSocket::Udp(s) => s.as_fd(),
        }
    }
}

/// What both ends share: the socket, the transport's name and a receive buffer.
#[derive(Debug)]
struct Socket {
    sock: DatagramSocket,
    transport: &'static str,
    scratch: [u8; SCRATCH_BYTES],
}

impl Socket {
    fn new(sock: DatagramSocket, transport: &'static str) -> Result<Self, LinkError> {
        sock.set_nonblocking().map_err(|e| LinkError::Open {
            transport,
            detail: format!("cannot make the socket non-blocking: {e}"),
        })?;
        Ok(Socket {
            sock,
            transport,
            scratch: [0; SCRATCH_BYTES],
        })
    }

    /// Sends `bytes` as one datagram, without waiting.
    fn send(&self, bytes: &[u8]) -> Result<(), LinkError> {
        match self.sock.send(bytes) {
            Ok(n) if n == bytes.len() => Ok(()),
            Ok(n) => Err(LinkError::Send {
                transport: self.transport,
                detail: format!("sent {n} of {} bytes", bytes.len()),
            }),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Err(LinkError::Send {
                transport: self.transport,
                detail: "the socket buffer is full (the peer has not received)".to_string(),
            }),
            Err(e) => Err(LinkError::Send {
                transport: self.transport,
                detail: e.to_string(),
            }),
        }
    }

    /// Receives one datagram of `expected` bytes into `scratch`, waiting until `deadline_ns`
    /// (monotonic) at most; `false` when the deadline passed with nothing.
    fn recv(&mut self, expected: usize, deadline_ns: u64) -> Result<bool, LinkError> {
        loop {
            match self.sock.recv(&mut self.scratch) {
                Ok(n) if n == expected => return Ok(true),
                Ok(n) => {
                    return Err(LinkError::Receive {
                        transport: self.transport,
                        detail: format!("a datagram of {n} bytes where {expected} were expected"),
                    })
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    return Err(LinkError::Receive {
                        transport: self.transport,
                        detail: e.to_string(),
                    })
                }
            }
            if monotonic_ns() >= deadline_ns {
                return Ok(false);
            }
            let readable =
                wait_readable(self.sock.fd(), deadline_ns).map_err(|e| LinkError::Receive {
                    transport: self.transport,
                    detail: format!("ppoll: {e}"),
                })?;
            if !readable && monotonic_ns() >= deadline_ns {
                return Ok(false);
            }
        }
    }
}

/// The plant's end over a datagram socket: sends samples, receives commands.
#[derive(Debug)]
pub struct DatagramPlantEnd {
    socket: Socket,
    sample_buf: [u8; SAMPLE_BYTES],
    command_buf: [u8; COMMAND_BYTES],
}

impl DatagramPlantEnd {
    /// The plant's end over `sock` (connected to the controller's socket), named `transport`
    /// in errors. Makes the socket non-blocking.
    pub fn new(sock: DatagramSocket, transport: &'static str) -> Result<Self, LinkError> {
        Ok(DatagramPlantEnd {
            socket: Socket::new(sock, transport)?,
            sample_buf: [0; SAMPLE_BYTES],
            command_buf: [0; COMMAND_BYTES],
        })
    }
}

impl PlantEnd for DatagramPlantEnd {
    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError> {
        encode_sample(sample, &mut self.sample_buf);
        self.socket.send(&self.sample_buf)
    }

    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError> {
        if !self.socket.recv(COMMAND_BYTES, deadline_ns)? {
            return Ok(None);
        }
        self.command_buf
            .copy_from_slice(&self.socket.scratch[..COMMAND_BYTES]);
        Ok(Some(decode_command(&self.command_buf)))
    }
}

/// The controller's end over a datagram socket: receives samples, sends commands.
#[derive(Debug)]
pub struct DatagramControllerEnd {
    socket: Socket,
    sample_buf: [u8; SAMPLE_BYTES],
    command_buf: [u8; COMMAND_BYTES],
}

impl DatagramControllerEnd {
    /// The controller's end over `sock` (connected to the plant's socket), named `transport`
    /// in errors. Makes the socket non-blocking.
    pub fn new(sock: DatagramSocket, transport: &'static str) -> Result<Self, LinkError> {
        Ok(DatagramControllerEnd {
            socket: Socket::new(sock, transport)?,
            sample_buf: [0; SAMPLE_BYTES],
            command_buf: [0; COMMAND_BYTES],
        })
    }
}

impl ControllerEnd for DatagramControllerEnd {
    fn recv_sample(&mut self, deadline_ns: u64) -> Result<Option<SampleMsg>, LinkError> {
        if !self.socket.recv(SAMPLE_BYTES, deadline_ns)? {
            return Ok(None);
        }
        self.sample_buf
            .copy_from_slice(&self.socket.scratch[..SAMPLE_BYTES]);
        Ok(Some(decode_sample(&self.sample_buf)))
    }

    fn send_command(&mut self, command: &CommandMsg) -> Result<(), LinkError> {
        encode_command(command, &mut self.command_buf);
        self.socket.send(&self.command_buf)
    }
}

/// A connected pair of ends over a Unix datagram `socketpair` (transport [`UNIX_DATAGRAM`]).
pub fn unix_pair() -> Result<(DatagramPlantEnd, DatagramControllerEnd), LinkError> {
    let open_err = |e: io::Error| LinkError::Open {
        transport: UNIX_DATAGRAM,
        detail: e.to_string(),
    };
    let (a, b) = UnixDatagram::pair().map_err(open_err)?;
    Ok((
        DatagramPlantEnd::new(a.into(), UNIX_DATAGRAM)?,
        DatagramControllerEnd::new(b.into(), UNIX_DATAGRAM)?,
    ))
}

/// A connected pair of ends over two UDP sockets bound to ephemeral ports of 127.0.0.1, each
/// connected to the other (transport [`UDP_LOOPBACK`]).
pub fn udp_loopback_pair() -> Result<(DatagramPlantEnd, DatagramControllerEnd), LinkError> {
    let open_err = |e: io::Error| LinkError::Open {
        transport: UDP_LOOPBACK,
        detail: e.to_string(),
    };
    let a = UdpSocket::bind("127.0.0.1:0").map_err(open_err)?;
    let b = UdpSocket::bind("127.0.0.1:0").map_err(open_err)?;
    a.connect(b.local_addr().map_err(open_err)?)
        .map_err(open_err)?;
    b.connect(a.local_addr().map_err(open_err)?)
        .map_err(open_err)?;
    Ok((
        DatagramPlantEnd::new(a.into(), UDP_LOOPBACK)?,
        DatagramControllerEnd::new(b.into(), UDP_LOOPBACK)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_datagram_of_the_wrong_length_is_an_error_naming_it() {
        let (a, b) = UnixDatagram::pair().unwrap();
        let mut c = DatagramControllerEnd::new(b.into(), UNIX_DATAGRAM).unwrap();
        a.send(&[0u8; 10]).unwrap();
        let e = c.recv_sample(monotonic_ns() + 1_000_000_000).unwrap_err();
        assert!(
            e.to_string()
                .contains("unix_datagram receive failed: a datagram of 10 bytes where 168"),
            "{e}"
        );
    }

    #[test]
    fn a_past_deadline_polls_once() {
        let (mut p, mut c) = udp_loopback_pair().unwrap();
        assert!(c.recv_sample(0).unwrap().is_none());
        p.send_sample(&SampleMsg {
            seq: 3,
            ..SampleMsg::default()
        })
        .unwrap();
        // Loopback delivery is synchronous: the datagram is queued when send returns.
        assert_eq!(c.recv_sample(0).unwrap().map(|s| s.seq), Some(3));
    }
}
