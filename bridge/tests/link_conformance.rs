//! The `Link` conformance suite against every transport that can run here.
//!
//! iceoryx2 runs in-process here (two nodes, as two processes would have); the cross-process
//! loop is tested end to end in `scenarios/tests/realtime.rs`.

use bridge::ipc::{IpcConfig, IpcControllerEnd, IpcNode, IpcPlantEnd};
use bridge::link::conformance;

fn iceoryx2_pair(lockstep: bool) -> impl FnMut() -> (IpcPlantEnd, IpcControllerEnd) {
    let mut n = 0;
    move || {
        n += 1;
        let cfg = IpcConfig::new(
            format!(
                "conformance-{}-{}-{n}-{lockstep}",
                std::process::id(),
                bridge::rt::monotonic_ns()
            ),
            lockstep,
        );
        let plant = IpcNode::open("conformance-plant", cfg.clone()).expect("plant node");
        let ctrl = IpcNode::open("conformance-controller", cfg).expect("controller node");
        // The controller subscribes first, as `hil run` orders it.
        let c = ctrl.controller_end(false).expect("controller end");
        let p = plant.plant_end().expect("plant end");
        (p, c)
    }
}

#[test]
fn iceoryx2_real_time_configuration_conforms() {
    conformance::run_all(iceoryx2_pair(false));
}

#[test]
fn iceoryx2_lockstep_configuration_conforms() {
    conformance::run_all(iceoryx2_pair(true));
}

#[test]
fn iceoryx2_busy_poll_conforms() {
    let mut n = 0;
    conformance::run_all(move || {
        n += 1;
        let cfg = IpcConfig::new(
            format!("conformance-busy-{}-{n}", std::process::id()),
            false,
        );
        let plant = IpcNode::open("conformance-plant", cfg.clone()).expect("plant node");
        let ctrl = IpcNode::open("conformance-controller", cfg).expect("controller node");
        let c = ctrl.controller_end(true).expect("controller end");
        let p = plant.plant_end().expect("plant end");
        (p, c)
    });
}
