//! The loop's command delay as a lockstep run models it (a scenario's `command_delay`): the
//! plant holds over period k the command of sample k - n, zeros before; 0 is today's run.

use std::path::Path;

use controller::LawKind;
use plant_emulator::Plant;
use scenarios::plan::{plan, RunFilter, RunPlan};
use sim::node::{CommandDelayLine, PlantNode};
use sim::runner::run_lockstep;

fn root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn plan_of(file: &str, law: LawKind) -> RunPlan {
    let s = scenarios::load(&root().join(file)).expect("scenario");
    let filter = RunFilter {
        controllers: vec![law],
        seeds: Some(vec![3]),
    };
    plan(&s.scenario, &filter).expect("plan").remove(0)
}

#[test]
fn a_delay_line_gives_back_each_command_n_periods_later_and_zeros_before() {
    let mut line = CommandDelayLine::new(3);
    assert_eq!(line.periods(), 3);
    let out: Vec<f64> = (1..=7)
        .map(|k| line.push([k as f64, 0.0, -(k as f64)])[0])
        .collect();
    assert_eq!(out, [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
    let mut none = CommandDelayLine::new(0);
    assert_eq!(none.push([1.5, 2.5, 3.5]), [1.5, 2.5, 3.5]);
}

#[test]
fn a_delayed_plant_is_the_undelayed_plant_fed_the_same_commands_n_periods_later() {
    // Three physical axes with sensor noise and friction: the delayed plant must be the same
    // plant, bit for bit, only fed later.
    let p = plan_of("scenarios/three-axis-scan.json", LawKind::Pid);
    let n = 4;
    let mut late = PlantNode::new(Plant::new(&p.plant, p.seed).unwrap()).with_command_delay(n);
    let mut plain = PlantNode::new(Plant::new(&p.plant, p.seed).unwrap());
    let command = |k: u64| {
        let x = k as f64 * 0.01;
        [(x % 1.0) * 0.8 - 0.4, (1.0 - x % 2.0) * 0.5, -0.3]
    };
    for k in 0..400u64 {
        let (_, a) = late.sample();
        let (_, b) = plain.sample();
        assert_eq!(a, b, "period {k}: the delayed plant's truth differs");
        late.apply_u(command(k));
        plain.apply_u(if k < n { [0.0; 3] } else { command(k - n) });
    }
}

#[test]
fn a_lockstep_run_with_a_delay_differs_from_one_without_and_zero_is_todays_run() {
    let mut p = plan_of("scenarios/paper-sine.json", LawKind::Pid);
    assert_eq!(
        p.command_delay_periods, 0,
        "the shipped scenario models no delay"
    );
    let today = run_lockstep(&p).unwrap();
    p.command_delay_periods = 0;
    assert_eq!(run_lockstep(&p).unwrap().rows, today.rows);
    p.command_delay_periods = 5;
    let late = run_lockstep(&p).unwrap();
    assert_eq!(late.rows.len(), today.rows.len());
    // The controller sees the same first sample, so its first command is the same; the plant
    // then moves differently.
    let plant_of = |r: &sim::runner::TraceRow| r.axes.map(|a| a.map(|x| x.plant));
    let first_diff = today
        .rows
        .iter()
        .zip(&late.rows)
        .position(|(a, b)| plant_of(a) != plant_of(b))
        .expect("a 5-period delay changes the run");
    assert!(first_diff >= 1, "sample 0 is measured before any command");
    // What the drive was given differs from the first period: the delay line holds zero.
    let applied = |r: &sim::runner::TraceRow| r.axes[0].map(|x| x.applied_u);
    assert_eq!(applied(&late.rows[0]), Some(0.0));
    assert_ne!(applied(&today.rows[0]), Some(0.0));
}

#[test]
fn a_scenario_delay_is_read_in_periods_or_us_and_a_fraction_of_a_period_is_refused() {
    let path = root().join("scenarios/paper-sine.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let with = |delay: &str| {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["command_delay"] = serde_json::from_str(delay).unwrap();
        scenarios::parse_str(&v.to_string(), &path)
    };
    let periods_of = |delay: &str| {
        let s = with(delay).expect("a valid delay");
        plan(&s, &RunFilter::default()).unwrap()[0].command_delay_periods
    };
    assert_eq!(periods_of(r#"{"periods": 3}"#), 3);
    assert_eq!(periods_of(r#"{"us": 7000}"#), 7);
    for (bad, field) in [
        (r#"{"us": 7500}"#, "command_delay.us"),
        (r#"{"us": -1000}"#, "command_delay.us"),
        (r#"{"periods": 2, "us": 2000}"#, "command_delay"),
        (r#"{}"#, "command_delay"),
        (r#"{"periods": 100000}"#, "command_delay.periods"),
    ] {
        let e = with(bad).expect_err(bad).to_string();
        assert!(e.contains(field), "{bad}: the error names {field}: {e}");
    }
    let e = with(r#"{"period": 2}"#).expect_err("misspelt").to_string();
    assert!(e.contains("period"), "{e}");
}
