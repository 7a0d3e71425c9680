//! `hil-fuzz [--iterations N] [--seed S] [--target NAME]`: runs every target (or one) for N
//! inputs each and prints what it found; exit 1 on any panic, naming the target, the
//! iteration and the seed that reproduce it (`--seed S --target NAME --only I`).

use std::process::ExitCode;

fn arg<T: std::str::FromStr>(args: &[String], name: &str) -> Result<Option<T>, String> {
    match args.iter().position(|a| a == name) {
        None => Ok(None),
        Some(i) => {
            let v = args
                .get(i + 1)
                .ok_or_else(|| format!("{name} needs a value"))?;
            v.parse()
                .map(Some)
                .map_err(|_| format!("{name}: expected a number or a name, got `{v}`"))
        }
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parsed = (|| -> Result<_, String> {
        Ok((
            arg::<u64>(&args, "--iterations")?.unwrap_or(1_000_000),
            arg::<u64>(&args, "--seed")?.unwrap_or(0),
            arg::<String>(&args, "--target")?,
            arg::<u64>(&args, "--only")?,
        ))
    })();
    let (iterations, seed, only_target, only) = match parsed {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let targets = fuzz::targets();
    let chosen: Vec<_> = targets
        .iter()
        .filter(|t| only_target.as_deref().is_none_or(|n| n == t.name))
        .collect();
    if chosen.is_empty() {
        let names: Vec<_> = targets.iter().map(|t| t.name).collect();
        eprintln!("error: --target: expected one of {}", names.join(", "));
        return ExitCode::from(2);
    }
    let mut failed = false;
    for t in chosen {
        if let Some(i) = only {
            let r = fuzz::run_one(t, seed, i);
            println!("{} iteration {i} (seed {seed}): {r:?}", t.name);
            failed |= r.is_err();
            continue;
        }
        let started = std::time::Instant::now();
        let o = fuzz::run(t, seed, iterations);
        println!(
            "{}: {} inputs, {} panics ({:.1} s)",
            o.target,
            o.iterations,
            o.panic_count,
            started.elapsed().as_secs_f64()
        );
        for (i, msg) in &o.panics {
            println!("  iteration {i} (seed {seed}): {msg}");
        }
        failed |= o.panic_count > 0;
    }
    if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
