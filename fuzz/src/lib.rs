//! Structured random and mutated inputs for the parts of the harness that read what another
//! party wrote (issue 14, item 5): the CAN frame decoders and assemblers, the shared-memory
//! message checks (codec, CRC, keyed MAC), the DBC files' round trip (the frames read through
//! the DBC's signal definitions give what the codec decodes) and the scenario loader with the
//! plan of its runs.
//! Each input must come back as a value or an error, never a panic; where a round trip is
//! defined (an encoded message decoded), it must give back every bit.
//!
//! No coverage-guided fuzzer builds on the stable toolchain here (cargo-fuzz and libFuzzer need
//! nightly and a C++ toolchain); this is the fallback the issue names: seeded ChaCha8 inputs,
//! half of them mutations of valid ones (bit flips, truncations, splices, boundary values), at
//! least 10^6 per target in CI (`hil-fuzz --iterations 1000000`, built with overflow checks),
//! fewer in the stage-1 test. A failure names the target, the iteration and the seed, which
//! reproduce it exactly; an input that runs for [`HANG_AFTER`] is a hang and ends the process
//! the same way.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod can;
mod dbc;
mod scenario;
mod wire;

/// One target: a name and a function that draws an input from the generator and runs it.
#[derive(Debug)]
pub struct Target {
    pub name: &'static str,
    run: fn(&mut Gen),
}

/// Every target.
pub fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "can-sample-assembler",
            run: can::sample_assembler,
        },
        Target {
            name: "can-command-decoder",
            run: can::command_decoder,
        },
        Target {
            name: "dbc-round-trip",
            run: dbc::round_trip,
        },
        Target {
            name: "wire-messages",
            run: wire::messages,
        },
        Target {
            name: "scenario-loader",
            run: scenario::loader,
        },
    ]
}

/// The inputs' generator: ChaCha8, the same on every machine for a seed.
#[derive(Debug)]
pub struct Gen(ChaCha8Rng);

impl Gen {
    pub fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }
    pub fn u64(&mut self) -> u64 {
        self.0.next_u64()
    }
    pub fn below(&mut self, n: usize) -> usize {
        self.0.random_range(0..n.max(1))
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.0.random_bool(p)
    }
    pub fn bytes(&mut self, out: &mut [u8]) {
        self.0.fill_bytes(out);
    }
    /// An f64 that is often a boundary: NaN, infinities, zeros, subnormals, huge, tiny.
    pub fn f64(&mut self) -> f64 {
        const EDGES: [f64; 10] = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            f64::MIN,
            1.0,
        ];
        match self.below(4) {
            0 => EDGES[self.below(EDGES.len())],
            1 => f64::from_bits(self.u64()),
            _ => (self.u64() as i64 as f64) * 1e-15,
        }
    }
    /// Mutates `buf` in place: a few bit flips, byte sets or boundary bytes.
    pub fn mutate(&mut self, buf: &mut [u8]) {
        if buf.is_empty() {
            return;
        }
        for _ in 0..=self.below(4) {
            let i = self.below(buf.len());
            match self.below(3) {
                0 => buf[i] ^= 1 << self.below(8),
                1 => buf[i] = [0x00, 0xff, 0x7f, 0x80][self.below(4)],
                _ => buf[i] = self.u64() as u8,
            }
        }
    }
}

/// What a target's run found.
#[derive(Debug)]
pub struct Outcome {
    pub target: &'static str,
    pub iterations: u64,
    /// The first panics: (iteration, message).
    pub panics: Vec<(u64, String)>,
    pub panic_count: u64,
}

/// Runs `iterations` inputs of `t` from `seed`; input i draws from the generator seeded with
/// `seed ^ i`-mixed state, so one iteration reproduces alone ([`run_one`]).
pub fn run(t: &Target, seed: u64, iterations: u64) -> Outcome {
    let mut out = Outcome {
        target: t.name,
        iterations,
        panics: Vec::new(),
        panic_count: 0,
    };
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    // The input being run, and whether the run is over, for the hang watchdog.
    let current = AtomicU64::new(0);
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| watch_for_hangs(t.name, seed, &current, &done));
        for i in 0..iterations {
            current.store(i, Ordering::Relaxed);
            if let Err(p) = run_one(t, seed, i) {
                out.panic_count += 1;
                if out.panics.len() < 5 {
                    out.panics.push((i, p));
                }
            }
        }
        done.store(true, Ordering::Relaxed);
    });
    std::panic::set_hook(hook);
    out
}

/// How long one input may run before it counts as a hang: an input takes microseconds, so
/// this is only ever reached by a loop that does not end (the first one this found: the
/// scenario locator on a mismatched bracket).
pub const HANG_AFTER: Duration = Duration::from_secs(20);

/// Ends the process with exit code 1, naming the input, when one input has run for
/// [`HANG_AFTER`]: a hang cannot be caught like a panic, and left alone it would spend the
/// whole CI budget and name nothing.
fn watch_for_hangs(target: &str, seed: u64, current: &AtomicU64, done: &AtomicBool) {
    let mut last = u64::MAX;
    let mut since = Instant::now();
    while !done.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
        let now = current.load(Ordering::Relaxed);
        if now != last {
            last = now;
            since = Instant::now();
        } else if since.elapsed() >= HANG_AFTER {
            eprintln!(
                "{target}: iteration {now} (seed {seed}) has run for {} s: a hang \
                 (reproduce: hil-fuzz --seed {seed} --target {target} --only {now})",
                HANG_AFTER.as_secs()
            );
            std::process::exit(1);
        }
    }
}

/// Runs iteration `i` of `t` from `seed`; `Err` with the panic's message.
pub fn run_one(t: &Target, seed: u64, i: u64) -> Result<(), String> {
    let mut g = Gen::new(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ i);
    catch_unwind(AssertUnwindSafe(|| (t.run)(&mut g))).map_err(|p| {
        p.downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "a panic without a message".into())
    })
}
