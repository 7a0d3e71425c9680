//! `--junit OUT.xml`: one JUnit test case per gate (and one per other reason a run failed),
//! so CI systems show the verdict as tests.

use std::path::Path;

use anyhow::{Context, Result};
use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};

use crate::report::GateResult;

/// Writes the JUnit report of `suite` (the scenario's name): a case per gate; `other` are the
/// failures that are not gates (a process that died, lost samples, ...), a case each, or one
/// passing case "the run completes cleanly" when there are none.
pub fn write(path: &Path, suite: &str, gates: &[GateResult], other: &[String]) -> Result<()> {
    let mut ts = TestSuite::new(suite);
    for g in gates {
        let status = if g.passed {
            TestCaseStatus::success()
        } else {
            let mut st = TestCaseStatus::non_success(NonSuccessKind::Failure);
            let bounds = match (g.min, g.max) {
                (Some(a), Some(b)) => format!("in [{a}, {b}]"),
                (Some(a), None) => format!(">= {a}"),
                (None, Some(b)) => format!("<= {b}"),
                (None, None) => "defined".into(),
            };
            st.set_message(match g.value {
                Some(v) => format!("value {v}, expected {bounds}"),
                None => format!("no value (undefined), expected {bounds}"),
            });
            st
        };
        let mut tc = TestCase::new(g.name.as_str(), status);
        tc.set_classname(format!("{suite}.{}", g.run_label));
        ts.add_test_case(tc);
    }
    if other.is_empty() {
        ts.add_test_case(TestCase::new(
            "the run completes cleanly",
            TestCaseStatus::success(),
        ));
    }
    for f in other {
        let mut st = TestCaseStatus::non_success(NonSuccessKind::Failure);
        st.set_message(f.as_str());
        ts.add_test_case(TestCase::new(f.as_str(), st));
    }
    let mut report = Report::new("hil");
    report.add_test_suite(ts);
    let xml = report
        .to_string()
        .context("cannot serialise the JUnit report")?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    crate::proc::write_atomic(path, xml.as_bytes())
}
