//! The scenario loader: the shipped scenarios, mutated (bytes flipped, cut, spliced, numbers
//! replaced by boundary values, nesting), parsed and, when valid, planned.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::Gen;

/// The shipped scenarios' texts, read once.
fn seeds() -> &'static [String] {
    static SEEDS: OnceLock<Vec<String>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        files.sort();
        files
            .iter()
            .map(|p| std::fs::read_to_string(p).unwrap_or_default())
            .collect()
    })
}

const TOKENS: [&str; 24] = [
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "Infinity",
    "null",
    "true",
    "\"\"",
    "[]",
    "{}",
    "18446744073709551615",
    "18446744073709551616",
    "-9223372036854775809",
    "4294967296",
    "0.0000001",
    "1e9",
    "3.4e38",
    "\"A\"",
    "\"pid\"",
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
    "\"\\u0000\"",
    "\u{1F600}",
];

/// Where numbers start in `t`.
fn number_starts(t: &[u8]) -> Vec<usize> {
    (0..t.len())
        .filter(|&i| {
            (t[i].is_ascii_digit() || t[i] == b'-')
                && (i == 0 || !(t[i - 1].is_ascii_alphanumeric() || t[i - 1] == b'.'))
        })
        .collect()
}

fn mutate(g: &mut Gen, text: &str) -> Vec<u8> {
    let mut t = text.as_bytes().to_vec();
    for _ in 0..=g.below(3) {
        if t.is_empty() {
            break;
        }
        match g.below(6) {
            0 => g.mutate(&mut t),
            1 => {
                // A number replaced by a boundary token.
                let starts = number_starts(&t);
                if let Some(&i) = starts.get(g.below(starts.len())) {
                    let end = (i + 1..t.len())
                        .find(|&j| !(t[j].is_ascii_digit() || b".eE+-".contains(&t[j])))
                        .unwrap_or(t.len());
                    let tok = TOKENS[g.below(TOKENS.len())].as_bytes();
                    t.splice(i..end, tok.iter().copied());
                }
            }
            2 => {
                let i = g.below(t.len());
                let n = g.below(64).min(t.len() - i);
                t.drain(i..i + n);
            }
            3 => {
                let i = g.below(t.len());
                let tok = TOKENS[g.below(TOKENS.len())].as_bytes();
                t.splice(i..i, tok.iter().copied());
            }
            4 => {
                // A piece of the text copied elsewhere.
                let a = g.below(t.len());
                let n = g.below(200).min(t.len() - a);
                let piece: Vec<u8> = t[a..a + n].to_vec();
                let at = g.below(t.len());
                t.splice(at..at, piece);
            }
            _ => t.truncate(g.below(t.len())),
        }
    }
    t
}

pub fn loader(g: &mut Gen) {
    let seeds = seeds();
    assert!(!seeds.is_empty(), "no shipped scenario to start from");
    let text = &seeds[g.below(seeds.len())];
    let bytes = mutate(g, text);
    let text = String::from_utf8_lossy(&bytes);
    let Ok(s) = scenarios::parse_str(&text, Path::new("fuzz.json")) else {
        return;
    };
    let _ = scenarios::plan::plan(&s, &scenarios::plan::RunFilter::default());
}
