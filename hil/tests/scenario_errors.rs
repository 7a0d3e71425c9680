//! Bad scenario input: each error names the file, the line and column, the field path and
//! what was expected. The cases edit a shipped file in place so the lines are real.

use std::path::Path;

mod common;
use common::{describe, hil, root};

fn shipped(name: &str) -> String {
    std::fs::read_to_string(root().join("scenarios").join(name)).unwrap()
}

/// Replaces the first `from` by `to`; returns the text and the 1-based line of the change.
fn edit(text: &str, from: &str, to: &str) -> (String, usize) {
    let at = text
        .find(from)
        .unwrap_or_else(|| panic!("`{from}` not in the scenario"));
    let line = text[..at].matches('\n').count() + 1;
    (text.replacen(from, to, 1), line)
}

fn error_of(text: &str) -> String {
    match scenarios::parse_str(text, Path::new("scenarios/x.json")) {
        Ok(_) => panic!("the scenario was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unknown_field_names_the_key_its_line_and_the_expected_fields() {
    let (text, line) = edit(&shipped("paper-sine.json"), "\"j0_kg_m2\"", "\"j0_kgm2\"");
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    assert!(
        e.contains("at `axes.A.plant.dynamics.reference.j0_kgm2`"),
        "{e}"
    );
    assert!(
        e.contains("unknown field `j0_kgm2`, expected one of"),
        "{e}"
    );
    assert!(e.contains("`j0_kg_m2`"), "{e}");
}

#[test]
fn wrong_type_names_the_field_and_the_expected_type() {
    let (text, line) = edit(
        &shipped("paper-sine.json"),
        "\"phi_max\": 28.0",
        "\"phi_max\": \"big\"",
    );
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    assert!(
        e.contains("at `axes.A.plant.dynamics.reference.phi_max`"),
        "{e}"
    );
    assert!(
        e.contains("invalid type: string \"big\", expected f64"),
        "{e}"
    );
}

#[test]
fn out_of_range_values_name_the_field_and_the_range() {
    let (text, line) = edit(
        &shipped("paper-sine.json"),
        "\"j0_kg_m2\": 0.255",
        "\"j0_kg_m2\": -0.2",
    );
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    assert!(
        e.contains("at `axes.A.plant.dynamics.reference.j0_kg_m2`: expected"),
        "{e}"
    );
    assert!(e.contains("got -0.2"), "{e}");

    let (text, line) = edit(&shipped("paper-sine.json"), "\"dj\": -0.15", "\"dj\": -1.5");
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    assert!(
        e.contains("at `runs[4].dj`: expected a fraction in (-1, 1), got -1.5"),
        "{e}"
    );

    let (text, line) = edit(
        &shipped("paper-sine.json"),
        "\"freq_hz\": 2.0",
        "\"freq_hz\": 0.0",
    );
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    assert!(e.contains("at `axes.A.reference.sine.freq_hz`"), "{e}");
}

#[test]
fn an_unknown_law_and_an_unknown_axis_list_the_choices() {
    let (text, line) = edit(
        &shipped("paper-steps.json"),
        "\"controller\": \"anftsmc\"",
        "\"controller\": \"lqr\"",
    );
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    assert!(
        e.contains("at `runs[2].controller`: unknown variant `lqr`"),
        "{e}"
    );
    assert!(e.contains("`pid`, `nftsmc`, `anftsmc`, `proposed`"), "{e}");

    let (text, _) = edit(&shipped("paper-steps.json"), "\"A\": {", "\"Q\": {");
    let e = error_of(&text);
    assert!(e.contains("an axis name: `A`, `R` or `P`"), "{e}");
}

#[test]
fn a_physical_axis_without_a_nominal_model_is_refused() {
    let text = shipped("bench-sine.json");
    let start = text.find("\"nominal\"").unwrap();
    let end = start + text[start..].find('}').unwrap() + 2;
    let text = format!("{}{}", &text[..start], &text[end..]);
    let e = error_of(&text);
    assert!(
        e.contains("at `axes.A.nominal`: expected a nominal model"),
        "{e}"
    );
}

#[test]
fn malformed_json_gives_the_parser_position() {
    let e = error_of("{\n  \"name\": \"x\",,\n}");
    assert!(e.starts_with("scenarios/x.json:2:"), "{e}");
}

#[test]
fn the_cli_exits_2_and_prints_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let (text, line) = edit(
        &shipped("paper-sine.json"),
        "\"duration_s\": 2.0",
        "\"duration_s\": -2.0",
    );
    let f = dir.path().join("bad.json");
    std::fs::write(&f, text).unwrap();
    let o = hil(&["sim", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&format!("bad.json:{line}:")), "{err}");
    assert!(
        err.contains("at `duration_s`: expected a finite number > 0, got -2"),
        "{err}"
    );

    let o = hil(&["sim", "scenarios/does-not-exist.json"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains("does-not-exist.json: cannot read the scenario"));
}

#[test]
fn a_duplicate_key_names_both_places_at_any_depth() {
    // serde_json keeps the last of two keys: the first `axes` would be silently dropped.
    let text = shipped("paper-steps.json");
    let (text, line) = edit(&text, "  \"runs\": [", "  \"axes\": {},\n  \"runs\": [");
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:3:")), "{e}");
    assert!(
        e.contains("at `axes`: duplicate key `axes` (first at line 9 column 3)"),
        "{e}"
    );

    // Deep inside: a second `j0_kg_m2` in the plant.
    let (text, line) = edit(
        &shipped("paper-sine.json"),
        "\"j0_kg_m2\": 0.255,",
        "\"j0_kg_m2\": 0.255, \"j0_kg_m2\": 0.3,",
    );
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    assert!(
        e.contains("at `axes.A.plant.dynamics.reference.j0_kg_m2`: duplicate key"),
        "{e}"
    );
}

#[test]
fn a_name_is_one_plain_path_component() {
    for bad in ["/tmp/evil", "../up", "a/b", "..", ".", "", "sp ace"] {
        let (text, line) = edit(
            &shipped("paper-sine.json"),
            "\"name\": \"paper-sine\"",
            &format!("\"name\": {bad:?}"),
        );
        let e = error_of(&text);
        assert!(
            e.starts_with(&format!("scenarios/x.json:{line}:")),
            "{bad}: {e}"
        );
        assert!(
            e.contains("at `name`: expected a plain file name"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn a_duration_is_at_least_one_period_and_at_most_1e7_s() {
    for bad in ["1e-9", "1e12", "1e308"] {
        let (text, line) = edit(
            &shipped("paper-sine.json"),
            "\"duration_s\": 2.0",
            &format!("\"duration_s\": {bad}"),
        );
        let e = error_of(&text);
        assert!(
            e.starts_with(&format!("scenarios/x.json:{line}:")),
            "{bad}: {e}"
        );
        assert!(
            e.contains("at `duration_s`: expected a duration in [0.001 s (one period), 1e7 s]"),
            "{bad}: {e}"
        );
    }
}

/// Found by hil-fuzz: text the parser stops on (a mismatched bracket inside a value, nesting a
/// million deep) is an error naming the place, never a hang or a stack overflow.
#[test]
fn malformed_or_deeply_nested_text_is_an_error_not_a_hang() {
    let (text, line) = edit(
        &shipped("paper-sine.json"),
        "\"phi_max\": 28.0",
        "\"phi_max\": {]",
    );
    let e = error_of(&text);
    assert!(e.starts_with(&format!("scenarios/x.json:{line}:")), "{e}");
    let deep = format!("{{\"axes\": {}", "[".repeat(1_000_000));
    let e = error_of(&deep);
    assert!(e.starts_with("scenarios/x.json:1:"), "{e}");
}
