//! The keyed MAC of the run's messages over iceoryx2 (issue 14): a command signed with another
//! key than the run's is refused by the plant's end and counted, never returned; a sample
//! likewise by the controller's end; with the run's key both go through. Real iceoryx2
//! services, in this process.

use transport::ipc::{IpcConfig, IpcNode};
use transport::link::{ControllerEnd, PlantEnd};
use transport::wire::{AxisCommand, CommandMsg, LinkKey, SampleMsg};

fn command(seq: u64) -> CommandMsg {
    let mut c = CommandMsg {
        seq,
        axes: [AxisCommand { u: 0.5 }; 3],
        ..CommandMsg::default()
    };
    c.seal();
    c
}

fn sample(seq: u64) -> SampleMsg {
    let mut s = SampleMsg {
        seq,
        plant_time_ns: seq * 1_000_000,
        ..SampleMsg::default()
    };
    s.seal();
    s
}

/// 200 ms from now on the monotonic clock.
fn soon() -> u64 {
    rt::monotonic_ns() + 200_000_000
}

#[test]
fn messages_without_the_runs_key_are_refused_and_counted_with_it_they_pass() {
    let run_key = LinkKey::random().unwrap();
    let other_key = LinkKey::random().unwrap();
    assert_ne!(run_key, other_key);
    let cfg = IpcConfig::new(format!("link-key-{}", std::process::id()), false);
    let plant = IpcNode::open(
        "link-key-plant",
        cfg.clone().with_key(Some(run_key.clone())),
    )
    .unwrap();
    // A controller end holding a different key: what a process without the run's key sends.
    let forger = IpcNode::open("link-key-forger", cfg.clone().with_key(Some(other_key))).unwrap();
    let mut plant_end = plant.plant_end().unwrap();
    let mut forger_end = forger.controller_end(false).unwrap();

    forger_end.send_command(&command(1)).unwrap();
    assert_eq!(
        plant_end.recv_command(soon()).unwrap(),
        None,
        "a forged command was returned"
    );
    assert_eq!(plant_end.forged(), 1);

    plant_end.send_sample(&sample(1)).unwrap();
    assert_eq!(
        forger_end.recv_sample(soon()).unwrap(),
        None,
        "a forged sample was returned"
    );
    assert_eq!(forger_end.forged(), 1);
    drop(forger_end);
    drop(forger);

    // The run's controller, with the run's key: accepted both ways, MAC checked.
    let ctrl = IpcNode::open("link-key-controller", cfg.with_key(Some(run_key.clone()))).unwrap();
    let mut ctrl_end = ctrl.controller_end(false).unwrap();
    ctrl_end.send_command(&command(2)).unwrap();
    let got = plant_end
        .recv_command(soon())
        .unwrap()
        .expect("the run's command");
    assert_eq!(got.seq, 2);
    assert!(got.is_intact());
    assert!(run_key.verify_command(&got));
    assert_eq!(plant_end.forged(), 1, "the run's command counted as forged");

    plant_end.send_sample(&sample(2)).unwrap();
    let got = ctrl_end
        .recv_sample(soon())
        .unwrap()
        .expect("the run's sample");
    assert_eq!(got.seq, 2);
    assert!(run_key.verify_sample(&got));
    assert_eq!(ctrl_end.forged(), 0);
}
