//! `--junit OUT.xml`: one JUnit test case per gate (and one per other reason a run failed),
//! so CI systems show the verdict as tests.
//!
//! Written by hand, to the intersection of the two JUnit schemas CI tools validate against:
//! the Jenkins xunit plugin's `junit-10.xsd` and the Apache Ant schema (windyroad
//! `JUnit.xsd`): a `testsuites` root without attributes holding one `testsuite` with `name`, `tests`,
//! `failures`, `errors`, `skipped`, `time`, `timestamp` (no time zone), `hostname`, `id` and
//! `package`, its children in the order `properties`, `testcase`*, `system-out`,
//! `system-err`; each `testcase` with `name`, `classname` and `time`; each `failure` with
//! `message` and `type`. No attribute outside both schemas (quick-junit wrote `disabled`,
//! which `junit-10.xsd` refuses). `hil/tests/junit_schemas.rs` validates the files.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use crate::report::{GateKind, GateResult};
use crate::verdict::Verdict;

/// What a failed gate's message says: the value and exactly which comparison failed, the
/// numbers printed as the shortest text that reads back as the same f64 (so a value printed
/// equal to its bound is equal to it, and an inclusive bound it equals passes).
pub fn gate_message(g: &GateResult) -> String {
    let bounds = match (g.min, g.max) {
        (Some(a), Some(b)) => format!("in [{a}, {b}]"),
        (Some(a), None) => format!(">= {a}"),
        (None, Some(b)) => format!("<= {b}"),
        (None, None) => "a defined value".into(),
    };
    let Some(v) = g.value else {
        return format!("no value (undefined), expected {bounds}");
    };
    if let Some(mn) = g.min.filter(|&mn| v.is_nan() || v < mn) {
        return format!("value {v} < min {mn} (expected {bounds})");
    }
    if let Some(mx) = g.max.filter(|&mx| v.is_nan() || v > mx) {
        return format!("value {v} > max {mx} (expected {bounds})");
    }
    if g.passed {
        format!("value {v}, {bounds}: passed")
    } else {
        // The gate's own condition is stricter than its bounds (its name says which).
        format!(
            "value {v} is {bounds}, but the gate's condition failed: {}",
            g.name
        )
    }
}

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            // XML 1.0 allows tab, newline and carriage return among the controls only.
            c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// A non-empty token for the Ant schema's `xs:token` attributes (`name` minLength 1).
fn token(s: &str) -> String {
    let t = s.split_whitespace().collect::<Vec<_>>().join(" ");
    if t.is_empty() {
        "unnamed".into()
    } else {
        t
    }
}

/// UTC `YYYY-MM-DDThh:mm:ss` (the Ant schema's timestamp has no time zone).
fn timestamp_utc() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "localhost".into())
}

struct Case {
    name: String,
    classname: String,
    failure: Option<(String, &'static str)>,
    /// Skipped, with the reason (a gate that did not judge, machine evidence that makes the
    /// run inconclusive, a run no gate judged).
    skipped: Option<String>,
}

/// The JUnit XML text of `suite` (see [`write()`]).
pub fn to_xml(suite: &str, gates: &[GateResult], other: &[String], verdict: Verdict) -> String {
    let cases = cases_of(suite, gates, other, verdict);
    let tests = cases.len();
    let failures = cases.iter().filter(|c| c.failure.is_some()).count();
    let skipped = cases.iter().filter(|c| c.skipped.is_some()).count();
    let suite_name = esc(&token(suite));
    let mut x = String::new();
    x.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    // The Ant schema declares no attribute on `testsuites`: the counts are on the suite.
    x.push_str("<testsuites>\n");
    let _ = writeln!(
        x,
        "    <testsuite name=\"{suite_name}\" tests=\"{tests}\" failures=\"{failures}\" \
         errors=\"0\" skipped=\"{skipped}\" time=\"0\" timestamp=\"{}\" hostname=\"{}\" id=\"0\" \
         package=\"{suite_name}\">",
        timestamp_utc(),
        esc(&token(&hostname()))
    );
    x.push_str("        <properties/>\n");
    for c in &cases {
        write_case(&mut x, c);
    }
    x.push_str("        <system-out/>\n        <system-err/>\n    </testsuite>\n</testsuites>\n");
    x
}

/// The cases of the suite, in order: one per gate, one for a run no gate judged, then one
/// per other failure (or one passing "the run completes cleanly" when there is none).
fn cases_of(suite: &str, gates: &[GateResult], other: &[String], verdict: Verdict) -> Vec<Case> {
    let mut cases = Vec::new();
    for g in gates {
        let evidence_failed = g.kind == GateKind::MachineEvidence && !g.passed;
        let skipped = match (g.judged, evidence_failed) {
            (false, _) => Some(g.note.clone().unwrap_or_else(|| "not judged".into())),
            (true, true) => Some(format!(
                "inconclusive: the machine, not the controller ({})",
                gate_message(g)
            )),
            _ => None,
        };
        cases.push(Case {
            name: g.name.clone(),
            classname: format!("{suite}.{}", g.run_label),
            failure: (g.fails_the_run()).then(|| (gate_message(g), "gate")),
            skipped,
        });
    }
    if verdict == Verdict::NotJudged {
        cases.push(Case {
            name: "a gate of the scenario judges the run".into(),
            classname: suite.to_string(),
            failure: None,
            skipped: Some("not judged: no gate of the scenario judged the run".into()),
        });
    }
    if other.is_empty() {
        cases.push(Case {
            name: "the run completes cleanly".into(),
            classname: suite.to_string(),
            failure: None,
            skipped: None,
        });
    }
    for f in other {
        cases.push(Case {
            name: f.clone(),
            classname: suite.to_string(),
            failure: Some((f.clone(), "run")),
            skipped: None,
        });
    }
    cases
}

/// Appends the `testcase` element of `c` to `x`: empty when it passed, else holding its
/// `skipped` or `failure` (a failure wins over a skip).
fn write_case(x: &mut String, c: &Case) {
    let head = format!(
        "        <testcase name=\"{}\" classname=\"{}\" time=\"0\"",
        esc(&token(&c.name)),
        esc(&token(&c.classname))
    );
    match (&c.failure, &c.skipped) {
        (None, None) => {
            let _ = writeln!(x, "{head}/>");
        }
        (None, Some(why)) => {
            let _ = writeln!(
                x,
                "{head}>\n            <skipped message=\"{}\"/>\n        </testcase>",
                esc(why)
            );
        }
        (Some((msg, kind)), _) => {
            let _ = writeln!(
                x,
                "{head}>\n            <failure message=\"{m}\" type=\"{kind}\">{m}</failure>\n        </testcase>",
                m = esc(msg)
            );
        }
    }
}

/// Writes the JUnit report of `suite` (the scenario's name): a case per gate; `other` are the
/// failures that are not gates (a process that died, lost samples, ...), a case each, or one
/// passing case "the run completes cleanly" when there are none.
/// A case per gate that did not judge, per failed gate of machine evidence, and one for a run
/// that no gate judged (`verdict` `not_judged`) is `skipped`, with the reason.
pub fn write(
    path: &Path,
    suite: &str,
    gates: &[GateResult],
    other: &[String],
    verdict: Verdict,
) -> Result<()> {
    let xml = to_xml(suite, gates, other, verdict);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    run_folder::write_atomic(path, xml.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate(value: Option<f64>, min: Option<f64>, max: Option<f64>, passed: bool) -> GateResult {
        GateResult {
            name: "g".into(),
            gate_index: Some(0),
            run_label: "pid".into(),
            seed: 0,
            value,
            max,
            min,
            passed,
            kind: GateKind::Scenario,
            judged: true,
            note: None,
        }
    }

    #[test]
    fn a_run_no_gate_judged_is_a_skipped_case_with_the_reason() {
        let x = to_xml("s", &[], &[], Verdict::NotJudged);
        assert!(x.contains("skipped=\"1\""), "{x}");
        assert!(x.contains("<skipped message=\"not judged: no gate"), "{x}");
        let x = to_xml(
            "s",
            &[gate(Some(1.0), None, Some(2.0), true)],
            &[],
            Verdict::Pass,
        );
        assert!(
            x.contains("skipped=\"0\"") && !x.contains("<skipped"),
            "{x}"
        );
        let mut stall = gate(Some(3.0), None, Some(2.0), false);
        stall.kind = GateKind::MachineEvidence;
        let x = to_xml("s", &[stall], &[], Verdict::Inconclusive);
        assert!(x.contains("failures=\"0\"") && x.contains("<skipped message=\"inconclusive"));
    }

    #[test]
    fn a_failed_gate_says_which_comparison_failed() {
        let m = gate_message(&gate(Some(2.5), None, Some(2.0), false));
        assert_eq!(m, "value 2.5 > max 2 (expected <= 2)");
        let m = gate_message(&gate(Some(1.0), Some(2.0), Some(3.0), false));
        assert_eq!(m, "value 1 < min 2 (expected in [2, 3])");
        // Printed with every digit: a value just over its bound never reads as equal to it.
        let m = gate_message(&gate(Some(2.000_000_000_000_000_4), None, Some(2.0), false));
        assert!(m.starts_with("value 2.0000000000000004 > max 2"), "{m}");
        // A value equal to an inclusive bound is not "the" failure: the message says so.
        let m = gate_message(&gate(Some(2.0), None, Some(2.0), false));
        assert!(!m.contains("> max"), "{m}");
        assert!(m.contains("the gate's condition failed: g"), "{m}");
        assert_eq!(
            gate_message(&gate(None, None, Some(1.0), false)),
            "no value (undefined), expected <= 1"
        );
    }

    #[test]
    fn timestamps_are_civil_utc() {
        let t = timestamp_utc();
        assert_eq!(t.len(), 19, "{t}");
        assert_eq!(&t[4..5], "-");
        assert_eq!(&t[10..11], "T");
    }
}
