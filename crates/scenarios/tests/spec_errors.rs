//! Bad scenario files are refused with the file, the line and what was expected.

use nearmiss_scenarios::{Scenario, BUILTIN};

fn halting() -> String {
    BUILTIN
        .iter()
        .find(|(n, _)| *n == "halting-car")
        .unwrap()
        .1
        .to_string()
}

/// Replaces the first line containing `needle` with `with`; returns the text and its line.
fn edit(needle: &str, with: &str) -> (String, usize) {
    let src = halting();
    let mut line = 0;
    let out: Vec<String> = src
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if line == 0 && l.contains(needle) {
                line = i + 1;
                with.to_string()
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(line > 0, "{needle} not in the file");
    (out.join("\n"), line)
}

fn error_of(src: &str) -> String {
    Scenario::from_source(src, "my.toml")
        .unwrap_err()
        .to_string()
}

#[test]
fn unknown_key_names_file_and_line() {
    let (src, line) = edit("horizon = 40.0", "horizon = 40.0\nhorizn = 3");
    let e = error_of(&src);
    assert!(e.starts_with(&format!("my.toml:{}:", line + 1)), "{e}");
    assert!(e.contains("horizn"), "{e}");
}

#[test]
fn negative_dt_is_refused_with_expectation() {
    let (src, line) = edit("dt = 0.1", "dt = -0.1");
    let e = error_of(&src);
    assert!(e.starts_with(&format!("my.toml:{line}:")), "{e}");
    assert!(e.contains("expected a finite number > 0"), "{e}");
}

#[test]
fn reversed_interval_is_refused() {
    let (src, line) = edit("accel = [1.3, 1.7]", "accel = [1.7, 1.3]");
    let e = error_of(&src);
    assert!(e.starts_with(&format!("my.toml:{line}:")), "{e}");
    assert!(e.contains("lo ≤ hi"), "{e}");
}

#[test]
fn unknown_policy_kind_lists_the_kinds() {
    let (src, line) = edit(
        "policy = { kind = \"halting\"",
        "policy = { kind = \"teleport\" }",
    );
    let e = error_of(&src);
    assert!(e.starts_with(&format!("my.toml:{line}:")), "{e}");
    assert!(e.contains("teleport") && e.contains("time-match"), "{e}");
}

#[test]
fn unknown_observation_component_is_located() {
    let (src, line) = edit("components = [", "components = [\"ego.y\", \"bus.x\"]");
    let e = error_of(&src);
    assert!(e.starts_with(&format!("my.toml:{line}:")), "{e}");
    assert!(e.contains("no vehicle named \"bus\""), "{e}");
}

#[test]
fn one_mode_is_not_enough() {
    let src = halting();
    let cut = src.rfind("[[modes]]").unwrap();
    let tail = &src[cut..];
    let hand = tail.find("[hand_switch]").unwrap();
    let src = format!("{}{}", &src[..cut], &tail[hand..]);
    let e = error_of(&src);
    assert!(e.contains("at least two [[modes]]"), "{e}");
}

#[test]
fn missing_required_key_and_bad_syntax() {
    let (src, _) = edit("horizon = 40.0", "");
    assert!(error_of(&src).contains("horizon"), "{}", error_of(&src));
    let (src, line) = edit("dt = 0.1", "dt = = 0.1");
    assert!(error_of(&src).starts_with(&format!("my.toml:{line}:")));
}

#[test]
fn missing_file_is_a_clear_error() {
    let e = Scenario::load("/no/such/file.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/no/such/file.toml") && e.contains("built-ins"),
        "{e}"
    );
}

#[test]
fn a_third_mode_is_a_file_change() {
    let src = halting().replace(
        "[hand_switch]",
        "[[modes]]\nname = \"normal\"\naccel = [0.8, 1.2]\nbrake = [-3.0, -2.8]\nheadway = 2.0\n\n[hand_switch]",
    );
    let s = Scenario::from_source(&src, "three.toml").unwrap();
    assert_eq!(s.spec.mode_names(), ["aggressive", "timid", "normal"]);
    assert!(s.named_policy("normal").is_some());
}
