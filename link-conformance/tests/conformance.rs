//! The `Link` conformance suite on every transport: one `#[test]` per case per transport,
//! named `<transport>::<case>` (`inproc::order_is_kept`).
//!
//! iceoryx2 runs in-process here (two nodes, as two processes would have); the cross-process
//! loop is tested end to end in `hil/tests/realtime.rs`. The SocketCAN cases need a kernel
//! with vcan: they are ignored here and run inside `scripts/vcan-in-vm` (`.ci/run` passes this
//! test binary to `scripts/can-suite`, which runs its ignored tests).
//!
//! To add a transport: a function returning a fresh connected pair, and one
//! `conformance_tests!` line.

use std::sync::atomic::{AtomicU64, Ordering};

use link_conformance::{conformance_tests, CanDelivery, Exact, ORDER_MESSAGES};
use transport::can::Variant;
use transport::datagram_link::{self, DatagramControllerEnd, DatagramPlantEnd};
use transport::ipc::{IpcConfig, IpcControllerEnd, IpcNode, IpcPlantEnd};
use transport::link::inproc::{InprocControllerEnd, InprocPlantEnd};
use transport::socketcan_link::{CanControllerEnd, CanPlantEnd};

/// A connected iceoryx2 pair on services of their own (unique per process, test and call).
fn iceoryx2_pair(lockstep: bool, busy_poll: bool) -> (IpcPlantEnd, IpcControllerEnd) {
    static N: AtomicU64 = AtomicU64::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let cfg = IpcConfig::new(
        format!(
            "conformance-{}-{}-{n}-{lockstep}-{busy_poll}",
            std::process::id(),
            rt::monotonic_ns()
        ),
        lockstep,
    );
    let plant = IpcNode::open("conformance-plant", cfg.clone()).expect("plant node");
    let ctrl = IpcNode::open("conformance-controller", cfg).expect("controller node");
    // The controller subscribes first, as `hil run` orders it.
    let c = ctrl.controller_end(busy_poll).expect("controller end");
    let p = plant.plant_end().expect("plant end");
    (p, c)
}

fn inproc_pair() -> (InprocPlantEnd, InprocControllerEnd) {
    transport::link::inproc::pair(ORDER_MESSAGES as usize).expect("in-process pair")
}

fn unix_pair() -> (DatagramPlantEnd, DatagramControllerEnd) {
    datagram_link::unix_pair().expect("unix datagram pair")
}

fn udp_pair() -> (DatagramPlantEnd, DatagramControllerEnd) {
    datagram_link::udp_loopback_pair().expect("udp loopback pair")
}

fn socketcan_pair(fd: bool) -> (CanPlantEnd, CanControllerEnd) {
    let iface = std::env::var("HIL_CAN_IFACE").unwrap_or_else(|_| "vcan0".into());
    let present = [true; 3];
    let c =
        CanControllerEnd::open(&iface, fd, &present, 1_000_000).unwrap_or_else(|e| panic!("{e}"));
    let p = CanPlantEnd::open(&iface, fd, &present).unwrap_or_else(|e| panic!("{e}"));
    (p, c)
}

/// A keyed run's CAN FD pair: the feedback and command frames carry the key's MAC.
fn socketcan_fd_keyed_pair() -> (CanPlantEnd, CanControllerEnd) {
    let key = transport::wire::LinkKey::random().expect("a key");
    let (p, c) = socketcan_pair(true);
    (p.with_key(Some(key.clone())), c.with_key(Some(key)))
}

conformance_tests!(iceoryx2_real_time, iceoryx2_pair(false, false), &Exact);
conformance_tests!(iceoryx2_lockstep, iceoryx2_pair(true, false), &Exact);
conformance_tests!(iceoryx2_busy_poll, iceoryx2_pair(false, true), &Exact);
conformance_tests!(inproc, inproc_pair(), &Exact);
conformance_tests!(unix_datagram, unix_pair(), &Exact);
conformance_tests!(udp_loopback, udp_pair(), &Exact);
conformance_tests!(
    socketcan_classic,
    socketcan_pair(false),
    &CanDelivery(Variant::Classic),
    ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"
);
conformance_tests!(
    socketcan_fd,
    socketcan_pair(true),
    &CanDelivery(Variant::Fd),
    ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"
);

#[test]
fn opening_can_on_a_kernel_without_can_says_so() {
    match transport::socketcan_link::kernel_has_can() {
        Ok(()) => {
            // This kernel has CAN: the error path cannot be exercised here; the CAN suite runs.
            let e = CanPlantEnd::open("hilnosuchif0", false, &[true; 3])
                .expect_err("no such interface");
            assert!(
                e.to_string().contains("no CAN interface `hilnosuchif0`"),
                "{e}"
            );
        }
        Err(_) => {
            let e = CanPlantEnd::open("vcan0", false, &[true; 3]).expect_err("no CAN here");
            let msg = e.to_string();
            assert!(
                msg.contains("EAFNOSUPPORT") && msg.contains("scripts/vcan-in-vm"),
                "{msg}"
            );
        }
    }
}
conformance_tests!(
    socketcan_fd_keyed,
    socketcan_fd_keyed_pair(),
    &CanDelivery(Variant::Fd),
    ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"
);
