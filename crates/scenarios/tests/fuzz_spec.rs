//! A fuzz target for the scenario parser and validator, driven by proptest (no nightly
//! toolchain here, so no `cargo fuzz`): structure-aware mutations of the five built-in files —
//! lines deleted, duplicated or swapped, numbers replaced by extreme values, keys swapped, the
//! text truncated. Parsing plus validation must never panic, and every refusal must locate
//! itself in the file (`FILE:LINE: …`).
//!
//! 256 cases (a few seconds in release); `PROPTEST_CASES` raises it for a longer run. A crash it
//! finds is kept below as a named regression test.

use nearmiss_scenarios::rng::{episode_rng, Process};
use nearmiss_scenarios::{Env, Policy, Scenario, ScenarioSpec, SettingChoice, BUILTIN};
use proptest::prelude::*;
use std::sync::Arc;

/// Numbers that break naive code.
const EXTREMES: [&str; 12] = [
    "0",
    "-1",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "1e-300",
    "18446744073709551615",
    "99999999999999999999999",
    "0.0",
    "-0.0",
];

/// Keys the files use, to swap one for another.
const KEYS: [&str; 12] = [
    "start",
    "heading",
    "speed",
    "max_speed",
    "min_speed",
    "route",
    "components",
    "accel",
    "brake",
    "reaction",
    "dt",
    "horizon",
];

#[derive(Clone, Debug)]
enum Mutation {
    DeleteLine(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    /// Replace the n-th number of the text by an extreme value.
    Number(usize, usize),
    /// Replace key a by key b on line n.
    SwapKey(usize, usize, usize),
    Truncate(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let n = 0usize..10_000;
    prop_oneof![
        n.clone().prop_map(Mutation::DeleteLine),
        n.clone().prop_map(Mutation::DuplicateLine),
        (n.clone(), n.clone()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        (n.clone(), 0..EXTREMES.len()).prop_map(|(a, b)| Mutation::Number(a, b)),
        (n.clone(), 0..KEYS.len(), 0..KEYS.len()).prop_map(|(a, b, c)| Mutation::SwapKey(a, b, c)),
        n.prop_map(Mutation::Truncate),
    ]
}

/// Byte ranges of the numbers in `text` (digits with sign, point and exponent).
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit()
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
        {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut j = i;
            while j < b.len()
                && (b[j].is_ascii_digit()
                    || b"._eE".contains(&b[j])
                    || ((b[j] == b'-' || b[j] == b'+') && b"eE".contains(&b[j - 1])))
            {
                j += 1;
            }
            out.push((start, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn apply(text: &str, m: &Mutation) -> String {
    let mut lines: Vec<&str> = text.lines().collect();
    if lines.is_empty() {
        return text.to_string();
    }
    let n = lines.len();
    match *m {
        Mutation::DeleteLine(i) => {
            lines.remove(i % n);
        }
        Mutation::DuplicateLine(i) => {
            let l = lines[i % n];
            lines.insert(i % n, l);
        }
        Mutation::SwapLines(a, b) => lines.swap(a % n, b % n),
        Mutation::Number(k, v) => {
            let nums = numbers(text);
            if nums.is_empty() {
                return text.to_string();
            }
            let (s, e) = nums[k % nums.len()];
            return format!("{}{}{}", &text[..s], EXTREMES[v], &text[e..]);
        }
        Mutation::SwapKey(i, a, b) => {
            let line = lines[i % n].replacen(KEYS[a], KEYS[b], 1);
            let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            out[i % n] = line;
            return out.join("\n") + "\n";
        }
        Mutation::Truncate(i) => {
            let mut cut = i % text.len().max(1);
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            return text[..cut].to_string();
        }
    }
    lines.join("\n") + "\n"
}

/// Parse + validate must return Ok or an error located in the file; a scenario accepted must
/// then run: an episode resets and steps under its first expert without panicking.
fn check(source: &str) -> Result<(), TestCaseError> {
    match Scenario::from_source(source, "fuzz.toml") {
        Ok(s) => {
            let s = Arc::new(s);
            let mut env = Env::new(Arc::clone(&s), SettingChoice::Mixed);
            let mut policy = s.expert(0);
            let mut rng = episode_rng(1, s.name(), 0, Process::Policy);
            policy.reset(&mut rng);
            env.reset_episode(1, 0);
            for _ in 0..50 {
                let a = policy.act(env.observation(), &mut rng);
                match env.step(a) {
                    Ok(o) if o.terminated || o.truncated => break,
                    Ok(_) => {}
                    Err(_) => break,
                }
            }
            Ok(())
        }
        Err(e) => {
            let text = e.to_string();
            prop_assert!(text.starts_with("fuzz.toml:"), "unlocated: {text}");
            prop_assert!(
                e.line.is_some() || text.contains("missing field"),
                "no line for: {text}"
            );
            prop_assert!(!e.message.is_empty());
            Ok(())
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(256),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_builtins_never_panic_and_errors_name_their_line(
        which in 0..BUILTIN.len(),
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        let mut text = BUILTIN[which].1.to_string();
        for m in &mutations {
            text = apply(&text, m);
        }
        check(&text)?;
    }
}

#[test]
fn every_builtin_parses() {
    for (name, src) in BUILTIN {
        ScenarioSpec::parse(src, name).unwrap_or_else(|e| panic!("{e}"));
    }
}

/// Inputs that crashed or hung commands before validation caught them (issue 16): each must
/// now be refused with its line.
#[test]
fn regressions_are_refused_with_their_line() {
    let src = BUILTIN[1].1; // halting-car
    for (from, to, needle) in [
        (
            r#"components = ["ego.y", "ego.vy", "ado.visible", "ado.y", "ado.vy"]"#,
            "components = []",
            "observation.components is empty",
        ),
        ("dt = 0.1", "dt = 1e-300", "steps per episode"),
        ("horizon = 40.0", "horizon = 1e12", "steps per episode"),
    ] {
        let e = ScenarioSpec::parse(&src.replacen(from, to, 1), "r.toml").unwrap_err();
        assert!(e.line.is_some() && e.message.contains(needle), "{e}");
    }
}
