//! Stage 1: every fuzz target, 20,000 inputs each from seed 1 (CI runs 10^6 per target with
//! `hil-fuzz`, see .ci/run): no input panics.

#[test]
fn no_input_of_any_target_panics() {
    let mut found = Vec::new();
    for t in fuzz::targets() {
        let o = fuzz::run(&t, 1, 20_000);
        if o.panic_count > 0 {
            found.push(format!(
                "{}: {} panics, first {:?}",
                o.target, o.panic_count, o.panics
            ));
        }
    }
    assert!(found.is_empty(), "{}", found.join("\n"));
}
