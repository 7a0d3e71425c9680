//! The bounds of every value a user gives the harness, in a scenario file or on the command
//! line, and the one parser of durations: `hil check`, `hil sim`, `hil run` and `hil soak`
//! apply the same rules, before any work starts.

/// The longest run the harness accepts, s (about 115 days): a duration must give a period
/// count that fits and a run that ends. Neither `hil sim` nor `hil run` reserves memory per
/// period up front; `hil run` and `hil soak` stream every period to disk, so their bound is
/// about time. `hil sim` keeps its runs' rows in memory: [`MAX_SIM_PERIODS`].
pub const MAX_DURATION_S: f64 = 1e7;

/// The most periods one `hil sim` run holds (its rows stay in memory for the metrics and
/// the trace, about 600 bytes each: 6 GB here, 2.8 h at 1 ms). A longer lockstep run is
/// refused before it starts (`hil run --lockstep` streams instead) rather than aborted when
/// the allocator gives up.
pub const MAX_SIM_PERIODS: u64 = 10_000_000;

/// Checks that a `hil sim` run of `periods` periods fits in memory ([`MAX_SIM_PERIODS`]).
pub fn check_sim_periods(periods: u64) -> Result<(), String> {
    if periods <= MAX_SIM_PERIODS {
        Ok(())
    } else {
        Err(format!(
            "{periods} periods; `hil sim` holds at most {MAX_SIM_PERIODS} periods of a run in              memory (use `hil run --lockstep`, which streams, for a longer lockstep run)"
        ))
    }
}

/// Checks a run's duration against the scenario's period: finite, at least one whole period
/// and at most [`MAX_DURATION_S`]. Returns what was expected on failure.
pub fn check_duration(duration_s: f64, period_ns: u64) -> Result<(), String> {
    let period_s = period_ns as f64 * 1e-9;
    if duration_s.is_finite() && duration_s >= period_s && duration_s <= MAX_DURATION_S {
        Ok(())
    } else {
        Err(format!(
            "a duration in [{period_s} s (one period), {MAX_DURATION_S:e} s]"
        ))
    }
}

/// Parses a duration: seconds as a plain number (`90`, `0.5`, `1e3`), or one or more
/// number-unit parts with the units `h`, `m` and `s` in that order (`90s`, `30m`, `2h`,
/// `1.5h`, `1h30m`, `1m30s`). Refuses zero, negative, non-finite and over-long durations
/// ([`MAX_DURATION_S`]); the check against the scenario's period is [`check_duration`].
pub fn parse_duration(s: &str) -> Result<f64, String> {
    let bad = || {
        format!(
            "`{s}`: expected a duration > 0 such as 90, 90s, 30m, 2h or 1h30m \
             (at most {MAX_DURATION_S:e} s)"
        )
    };
    let t = s.trim();
    if t.is_empty() {
        return Err(bad());
    }
    let total = if let Ok(v) = t.parse::<f64>() {
        // `inf`, `nan` parse as f64: refused below.
        v
    } else {
        let mut total = 0.0;
        let mut rest = t;
        let mut last_unit = 0usize;
        while !rest.is_empty() {
            let end = rest
                .find(|c: char| !(c.is_ascii_digit() || c == '.'))
                .ok_or_else(bad)?;
            let num: f64 = rest[..end].parse().map_err(|_| bad())?;
            let (unit, mult) = match rest[end..].chars().next() {
                Some('h') => (1, 3600.0),
                Some('m') => (2, 60.0),
                Some('s') => (3, 1.0),
                _ => return Err(bad()),
            };
            if unit <= last_unit {
                return Err(bad());
            }
            last_unit = unit;
            total += num * mult;
            rest = &rest[end + 1..];
        }
        total
    };
    if total.is_finite() && total > 0.0 && total <= MAX_DURATION_S {
        Ok(total)
    } else {
        Err(bad())
    }
}

/// Checks a command deadline against the period: > 0 and < the period.
pub fn check_deadline_us(deadline_us: u64, period_ns: u64) -> Result<(), String> {
    let period_us = period_ns / 1000;
    if deadline_us > 0 && deadline_us.saturating_mul(1000) < period_ns {
        Ok(())
    } else {
        Err(format!(
            "--deadline-us: expected a deadline > 0 and < the period ({period_us} us), got \
             {deadline_us}"
        ))
    }
}

/// Checks `--safe-after-misses`: at least one miss (0 would put the plant in its safe state
/// before the first command).
pub fn check_safe_after_misses(n: u64) -> Result<(), String> {
    if n >= 1 {
        Ok(())
    } else {
        Err("--safe-after-misses: expected at least 1 consecutive miss, got 0".into())
    }
}

/// Checks a SCHED_FIFO priority: 1..=99.
pub fn check_priority(p: u8) -> Result<(), String> {
    if (1..=99).contains(&p) {
        Ok(())
    } else {
        Err(format!(
            "--priority: expected a SCHED_FIFO priority in 1..=99, got {p}"
        ))
    }
}

/// Checks `--max-demand`: a finite number > 0.
pub fn check_max_demand(u: f64) -> Result<(), String> {
    if u.is_finite() && u > 0.0 {
        Ok(())
    } else {
        Err(format!(
            "--max-demand: expected a finite demand limit > 0 (drive units), got {u}"
        ))
    }
}

/// Whether a scenario name can be used as one file-name component of an output path:
/// `[A-Za-z0-9._-]+`, not `.` or `..`.
pub fn is_plain_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
}

/// The JSON Schema pattern of [`is_plain_name`] (`.` and `..` are refused by a `not`).
pub const NAME_PATTERN: &str = "^[A-Za-z0-9._-]+$";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_parse_the_same_forms_everywhere() {
        assert_eq!(parse_duration("90"), Ok(90.0));
        assert_eq!(parse_duration("0.5"), Ok(0.5));
        assert_eq!(parse_duration("90s"), Ok(90.0));
        assert_eq!(parse_duration("30m"), Ok(1800.0));
        assert_eq!(parse_duration("2h"), Ok(7200.0));
        assert_eq!(parse_duration("1.5h"), Ok(5400.0));
        assert_eq!(parse_duration("1h30m"), Ok(5400.0));
        assert_eq!(parse_duration("1m30s"), Ok(90.0));
        for bad in [
            "", "0", "-1", "nan", "inf", "1e308", "1e12", "2x", "h", "30m1h", "1h1h", "1.2.3s", "s",
        ] {
            assert!(parse_duration(bad).is_err(), "{bad} was accepted");
        }
    }

    #[test]
    fn a_duration_is_at_least_one_period_and_bounded() {
        assert!(check_duration(1e-9, 1_000_000).is_err());
        assert!(check_duration(0.001, 1_000_000).is_ok());
        assert!(check_duration(1e7, 1_000_000).is_ok());
        assert!(check_duration(1e12, 1_000_000).is_err());
        assert!(check_duration(f64::NAN, 1_000_000).is_err());
    }

    #[test]
    fn a_deadline_is_inside_the_period() {
        assert!(check_deadline_us(0, 1_000_000).is_err());
        assert!(check_deadline_us(500, 1_000_000).is_ok());
        assert!(check_deadline_us(999, 1_000_000).is_ok());
        assert!(check_deadline_us(1000, 1_000_000).is_err());
        assert!(check_deadline_us(u64::MAX, 1_000_000).is_err());
    }

    #[test]
    fn names_are_one_path_component() {
        for ok in ["paper-sine", "a.b_c-1"] {
            assert!(is_plain_name(ok), "{ok}");
        }
        for bad in ["", ".", "..", "/tmp/x", "../x", "a/b", "a b", "é"] {
            assert!(!is_plain_name(bad), "{bad}");
        }
    }
}
