//! One 1 ms lockstep period: measure the sensors, run the laws, integrate the plant. The
//! three-axis physical plant with the proposed law (RK4 and the fast integrator), the one-axis
//! reference plant (RK4 and the exact integrator), and on the exact one-axis plant each of
//! the four laws. The numbers go in docs/performance.md.

use std::path::Path;

use criterion::{black_box, criterion_group, criterion_main, Criterion};

use controller::LawKind;
use plant_emulator::Plant;
use scenarios::plan::{plan, RunFilter, RunPlan};
use sim::node::{ControllerNode, PlantNode};

fn plan_of(file: &str) -> RunPlan {
    plan_with(file, LawKind::Proposed)
}

fn plan_with(file: &str, law: LawKind) -> RunPlan {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let s = scenarios::load(&root.join(file)).expect("scenario");
    let filter = RunFilter {
        controllers: vec![law],
        seeds: Some(vec![0]),
    };
    plan(&s.scenario, &filter).expect("plan").remove(0)
}

fn bench_period(c: &mut Criterion, name: &str, p: &RunPlan) {
    let mut plant = PlantNode::new(Plant::new(&p.plant, p.seed).expect("plant"));
    let mut ctrl = ControllerNode::new(p.laws.clone(), p.plant.period_ns as f64 * 1e-9);
    c.bench_function(name, |b| {
        b.iter(|| {
            let (sample, _) = plant.sample();
            let (cmd, steps) = ctrl.step(black_box(&sample)).expect("built-in laws");
            plant.apply(black_box(&cmd));
            black_box(steps);
        })
    });
}

fn lockstep(c: &mut Criterion) {
    // All three axes on the physical plant (friction, current loop, imbalance, sensors).
    bench_period(
        c,
        "period_1ms/three_axis_physical/proposed",
        &plan_of("scenarios/three-axis-scan.json"),
    );
    // The same with the fast integrator (`hil sim --integrator fast`): the current loops in
    // closed form, 100 us sub-steps.
    let mut fast = plan_of("scenarios/three-axis-scan.json");
    for a in fast.plant.axes.iter_mut().flatten() {
        if let plant_emulator::PlantModel::Physical(q) = &mut a.dynamics {
            q.integrator = plant_emulator::PhysicalIntegrator::Fast;
        }
    }
    bench_period(c, "period_1ms/three_axis_physical_fast/proposed", &fast);
    // The reference plant, one axis (Case 1).
    let mut p = plan_of("scenarios/paper-sine.json");
    bench_period(c, "period_1ms/one_axis_reference/proposed", &p);
    // The same with the exact zero-order-hold integrator (`hil sim --integrator exact`).
    for a in p.plant.axes.iter_mut().flatten() {
        if let plant_emulator::PlantModel::Reference(r) = &mut a.dynamics {
            r.integrator = plant_emulator::Integrator::Exact;
        }
    }
    bench_period(c, "period_1ms/one_axis_reference_exact/proposed", &p);
    // The other three laws on the same exact plant: what the law costs beside the plant
    // (PID has no transcendental; the sliding-mode laws take a `pow`, and an `expm1` where
    // their switching gain is variable, as the paper presets of NFTSMC and the proposed
    // law have it).
    for law in [LawKind::Pid, LawKind::Nftsmc, LawKind::Anftsmc] {
        let mut p = plan_with("scenarios/paper-sine.json", law);
        for a in p.plant.axes.iter_mut().flatten() {
            if let plant_emulator::PlantModel::Reference(r) = &mut a.dynamics {
                r.integrator = plant_emulator::Integrator::Exact;
            }
        }
        let name = format!("period_1ms/one_axis_reference_exact/{}", law.name());
        bench_period(c, &name, &p);
    }
}

criterion_group!(benches, lockstep);
criterion_main!(benches);
