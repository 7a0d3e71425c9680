//! The JSON Schema of scenario files (`hil schema`, shipped as `scenarios/schema.json`):
//! schemars' schema of [`crate::doc::Scenario`], with every constraint of
//! [`crate::validate`] that JSON Schema (draft 7) can express added on top, so that an editor
//! or `jsonschema` refuses what `hil check` refuses. What it cannot express (a bound relative
//! to another field, such as `rk4_step_ns` dividing `period_ns`, or a duration of at least one
//! period) stays in `validate` only. `hil/tests/schema_agrees.rs` checks both on a
//! corpus of invalid files.

use serde_json::{json, Map, Value};

use crate::limits::{MAX_DURATION_S, NAME_PATTERN};

/// The schema, pretty-printed, with a final newline.
pub fn schema_json() -> String {
    let schema = schemars::schema_for!(crate::doc::Scenario);
    let mut v = serde_json::to_value(&schema).unwrap_or_default();
    constrain(&mut v);
    let mut s = serde_json::to_string_pretty(&v).unwrap_or_default();
    s.push('\n');
    s
}

/// The object at `pointer` (a JSON pointer); panics when schemars' layout changed, so that a
/// stale constraint fails `hil schema` and its test instead of vanishing.
fn at<'a>(root: &'a mut Value, pointer: &str) -> &'a mut Map<String, Value> {
    root.pointer_mut(pointer)
        .and_then(Value::as_object_mut)
        .unwrap_or_else(|| panic!("schema: no object at {pointer}"))
}

/// Merges `extra` (an object) into the schema object at `pointer`.
fn add(root: &mut Value, pointer: &str, extra: Value) {
    let o = at(root, pointer);
    if let Value::Object(e) = extra {
        o.extend(e);
    }
}

fn axis_keys() -> Value {
    json!({"enum": plant_emulator::Axis::NAMES})
}

fn positive() -> Value {
    json!({"exclusiveMinimum": 0.0})
}

fn at_least_zero() -> Value {
    json!({"minimum": 0.0})
}

fn duration() -> Value {
    json!({"exclusiveMinimum": 0.0, "maximum": MAX_DURATION_S})
}

/// Adds the constraints of `validate` that JSON Schema can express.
pub fn constrain(s: &mut Value) {
    constrain_top_level(s);
    let d = "/definitions";
    constrain_metrics_and_runs(s, d);
    constrain_gates(s, d);
    constrain_soak(s, d);
    constrain_faults(s, d);
    constrain_plants_and_references(s, d);
}

/// The document's own fields: `name`, `duration_s`, `period_ns`, `rk4_step_ns`, `seeds`,
/// `axes`, `runs` and `faults`.
fn constrain_top_level(s: &mut Value) {
    let root = "/properties";
    add(
        s,
        &format!("{root}/name"),
        json!({"pattern": NAME_PATTERN, "not": {"enum": [".", ".."]}}),
    );
    add(s, &format!("{root}/duration_s"), duration());
    add(s, &format!("{root}/period_ns"), json!({"minimum": 1}));
    add(s, &format!("{root}/rk4_step_ns"), json!({"minimum": 1}));
    add(s, &format!("{root}/seeds"), json!({"minItems": 1}));
    add(
        s,
        &format!("{root}/axes"),
        json!({"minProperties": 1, "propertyNames": axis_keys()}),
    );
    add(s, &format!("{root}/runs"), json!({"minItems": 1}));
    add(s, &format!("{root}/faults"), json!({"maxItems": 32}));
}

/// The metric windows (`MetricWindows`) and each run (`RunSpec`: `dj`, `reference`), under
/// the definitions at `d`.
fn constrain_metrics_and_runs(s: &mut Value, d: &str) {
    add(
        s,
        &format!("{d}/MetricWindows/properties/window_start_s"),
        at_least_zero(),
    );
    add(
        s,
        &format!("{d}/MetricWindows/properties/pre_disturbance_end_s"),
        positive(),
    );
    add(
        s,
        &format!("{d}/MetricWindows/properties/convergence_band_deg"),
        positive(),
    );
    add(
        s,
        &format!("{d}/RunSpec/properties/dj"),
        json!({"exclusiveMinimum": -1.0, "exclusiveMaximum": 1.0}),
    );
    add(
        s,
        &format!("{d}/RunSpec/properties/reference"),
        json!({"propertyNames": axis_keys()}),
    );
}

/// The metric gates (`Gate`: a `max` or a `min`) and the timing gates (`TimingGates`).
fn constrain_gates(s: &mut Value, d: &str) {
    // A gate bounds its metric from above, below or both.
    add(
        s,
        &format!("{d}/Gate"),
        json!({"anyOf": [
            {"required": ["max"], "properties": {"max": {"type": "number"}}},
            {"required": ["min"], "properties": {"min": {"type": "number"}}}
        ]}),
    );
    add(
        s,
        &format!("{d}/TimingGates/properties/max_round_trip_p99_us"),
        positive(),
    );
}

/// The soak settings (`SoakSpec`): duration, settle and recovery times, tracking bounds.
fn constrain_soak(s: &mut Value, d: &str) {
    add(
        s,
        &format!("{d}/SoakSpec/properties/duration_s"),
        duration(),
    );
    add(
        s,
        &format!("{d}/SoakSpec/properties/settle_s"),
        at_least_zero(),
    );
    add(
        s,
        &format!("{d}/SoakSpec/properties/fault_recovery_s"),
        at_least_zero(),
    );
    add(
        s,
        &format!("{d}/SoakSpec/properties/max_tracking_error_deg"),
        json!({"propertyNames": axis_keys()}),
    );
    add(
        s,
        &format!("{d}/SoakSpec/properties/max_tracking_error_deg/additionalProperties"),
        positive(),
    );
}

/// Each fault entry's times (`FaultEntry`: `start_s`, `duration_s`, `recovery_s`).
fn constrain_faults(s: &mut Value, d: &str) {
    add(
        s,
        &format!("{d}/FaultEntry/properties/start_s"),
        at_least_zero(),
    );
    add(
        s,
        &format!("{d}/FaultEntry/properties/duration_s"),
        positive(),
    );
    add(
        s,
        &format!("{d}/FaultEntry/properties/recovery_s"),
        at_least_zero(),
    );
}

/// The plants' inertias (reference and physical models) and the sine reference's frequency.
fn constrain_plants_and_references(s: &mut Value, d: &str) {
    add(
        s,
        &format!("{d}/ReferencePlantParams/properties/j0_kg_m2"),
        positive(),
    );
    add(
        s,
        &format!("{d}/PhysicalPlantParams/properties/j0_kg_m2"),
        positive(),
    );
    add(
        s,
        &format!("{d}/Reference/oneOf/0/properties/sine/properties/freq_hz"),
        positive(),
    );
}
