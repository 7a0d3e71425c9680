//! Exactly one publisher per service of a run (issue 14): a second process that opens the
//! run's command (or sample) service cannot publish into it, so no command reaches the plant
//! but the run's controller's. Real iceoryx2 services, in this process.

use transport::ipc::{IpcConfig, IpcNode};

#[test]
fn a_second_command_or_sample_publisher_on_a_run_is_refused() {
    let cfg = IpcConfig::new(format!("one-pub-{}", std::process::id()), false);
    let plant = IpcNode::open("one-pub-plant", cfg.clone()).unwrap();
    let ctrl = IpcNode::open("one-pub-controller", cfg.clone()).unwrap();
    let _plant_end = plant.plant_end().unwrap();
    let _ctrl_end = ctrl.controller_end(false).unwrap();
    // The intruder: another node of the same user, knowing the run id.
    let intruder = IpcNode::open("one-pub-intruder", cfg).unwrap();
    let e = intruder
        .controller_end(false)
        .expect_err("a second command publisher must be refused");
    assert!(!format!("{e}").is_empty());
    assert!(
        intruder.plant_end().is_err(),
        "a second sample publisher must be refused"
    );
    let first = intruder.truth_publisher();
    assert!(
        first.is_ok(),
        "the truth service has no publisher yet here: the first one is admitted"
    );
    assert!(
        intruder.truth_publisher().is_err(),
        "and a second one is refused"
    );
}
