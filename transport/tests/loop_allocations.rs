//! What the per-period operations of the iceoryx2 link allocate, counted with a counting
//! global allocator around each operation after a warm-up.
//!
//! The in-process and datagram links allocate nothing per message (their buffers are made with
//! the ends). Over iceoryx2, receiving and waiting allocate nothing; publishing allocates
//! exactly once per message:
//! iceoryx2 0.10's `Publisher::loan_uninit` creates the sample's shared state with
//! `ArcThreadSafetyPolicy::new` (one small heap block; `send_copy` takes the same path). The
//! harness cannot avoid it without patching iceoryx2; the real-time loops report these link
//! allocations apart from their own (which must be zero).

#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use rt::monotonic_ns;
use transport::datagram_link;
use transport::ipc::{IpcConfig, IpcNode};
use transport::link::{ControllerEnd, PlantEnd};
use transport::wire::{CommandMsg, SampleMsg, TelemetryMsg, TruthMsg};

static N: AtomicU64 = AtomicU64::new(0);

/// Counts one allocation, process-wide (a link's helper thread, if it had one, counts too).
fn counted() {
    N.fetch_add(1, Ordering::Relaxed);
}

struct Counting;

// SAFETY: forwards to `System` unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        counted();
        // SAFETY: the caller's contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller's contract.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        counted();
        // SAFETY: the caller's contract.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// The counter is process-wide, so this binary has one test, which runs the cases in turn:
/// with two, the test harness's own thread allocated while it reported the first one's end,
/// inside a measured call of the second (`[0, 0, 0, 0, 5]` once in 4 runs).
#[test]
fn the_links_allocate_per_message_what_their_docs_say() {
    receiving_allocates_nothing_and_each_publish_allocates_once_in_iceoryx2();
    the_in_process_and_datagram_links_allocate_nothing_per_message();
}

/// The allocations made in the process while `f` ran.
fn count(f: impl FnOnce()) -> u64 {
    let before = N.load(Ordering::Relaxed);
    f();
    N.load(Ordering::Relaxed) - before
}
fn receiving_allocates_nothing_and_each_publish_allocates_once_in_iceoryx2() {
    let cfg = IpcConfig::new(format!("alloc-{}", std::process::id()), false);
    let pn = IpcNode::open("alloc-plant", cfg.clone()).unwrap();
    let cn = IpcNode::open("alloc-controller", cfg.clone()).unwrap();
    let bn = IpcNode::open("alloc-bridge", cfg).unwrap();
    let mut c = cn.controller_end(false).unwrap();
    let mon = bn.monitor().unwrap();
    let mut p = pn.plant_end().unwrap();
    let mut truth = pn.truth_publisher().unwrap();
    let mut telemetry = cn.telemetry_publisher().unwrap();
    let mut totals = [0u64; 8];
    for k in 0..200u64 {
        let s = SampleMsg {
            seq: k,
            ..Default::default()
        };
        let n = [
            count(|| p.send_sample(&s).unwrap()),
            count(|| {
                c.recv_sample(monotonic_ns() + 1_000_000_000)
                    .unwrap()
                    .unwrap();
            }),
            count(|| {
                c.send_command(&CommandMsg {
                    seq: k,
                    ..Default::default()
                })
                .unwrap()
            }),
            count(|| {
                telemetry
                    .send(&TelemetryMsg {
                        seq: k,
                        ..Default::default()
                    })
                    .unwrap()
            }),
            count(|| {
                p.recv_command(monotonic_ns() + 1_000_000_000)
                    .unwrap()
                    .unwrap();
            }),
            count(|| {
                truth
                    .send(&TruthMsg {
                        seq: k,
                        ..Default::default()
                    })
                    .unwrap()
            }),
            count(|| {
                assert!(p.recv_command(monotonic_ns() + 50_000).unwrap().is_none());
            }),
            count(|| {
                while mon.next_sample().unwrap().is_some() {}
                while mon.next_truth().unwrap().is_some() {}
            }),
        ];
        if k >= 10 {
            for (t, x) in totals.iter_mut().zip(n) {
                *t += x;
            }
        }
    }
    let names = [
        "send_sample",
        "recv_sample",
        "send_command",
        "send_telemetry",
        "recv_command",
        "send_truth",
        "recv_command (timeout)",
        "monitor drain",
    ];
    let report: Vec<String> = names
        .iter()
        .zip(totals)
        .map(|(n, t)| format!("{n}: {t}"))
        .collect();
    // 190 periods counted: one allocation per published message, none elsewhere.
    assert_eq!(
        totals,
        [190, 0, 190, 190, 0, 190, 0, 0],
        "allocations over 190 periods: {report:?}"
    );
}

/// Allocations per operation of one pair over 190 lockstep periods after 10 of warm-up:
/// send_sample, recv_sample, send_command, recv_command, a receive that times out.
fn per_message_allocations(mut p: impl PlantEnd, mut c: impl ControllerEnd) -> [u64; 5] {
    let mut totals = [0u64; 5];
    for k in 0..200u64 {
        let s = SampleMsg {
            seq: k,
            ..Default::default()
        };
        let cmd = CommandMsg {
            seq: k,
            ..Default::default()
        };
        let n = [
            count(|| p.send_sample(&s).unwrap()),
            count(|| {
                c.recv_sample(monotonic_ns() + 1_000_000_000)
                    .unwrap()
                    .unwrap();
            }),
            count(|| c.send_command(&cmd).unwrap()),
            count(|| {
                p.recv_command(monotonic_ns() + 1_000_000_000)
                    .unwrap()
                    .unwrap();
            }),
            count(|| {
                assert!(p.recv_command(monotonic_ns() + 50_000).unwrap().is_none());
            }),
        ];
        if k >= 10 {
            for (t, x) in totals.iter_mut().zip(n) {
                *t += x;
            }
        }
    }
    totals
}

fn the_in_process_and_datagram_links_allocate_nothing_per_message() {
    let (p, c) = transport::link::inproc::pair(4).unwrap();
    assert_eq!(per_message_allocations(p, c), [0; 5], "in-process");
    let (p, c) = datagram_link::unix_pair().unwrap();
    assert_eq!(per_message_allocations(p, c), [0; 5], "unix datagram");
    let (p, c) = datagram_link::udp_loopback_pair().unwrap();
    assert_eq!(per_message_allocations(p, c), [0; 5], "udp loopback");
}
