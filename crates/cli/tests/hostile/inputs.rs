//! Hostile-input tests: inputs (issue 16, classes 3, 8, 9, 10 and 11).
//!
//! Every number a flag or a file gives is bounded and checked before anything allocates or
//! runs; every scenario is validated when it is loaded; user errors exit 2 with a message that
//! names what was expected, internal ones 1; nothing exits 101 (panic) or 134 (abort).

use crate::common::{assert_exit, nearmiss, scratch, stderr, stdout};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs the binary, killing it after `secs` seconds (a hang fails the test, not the suite).
fn nearmiss_within(args: &[&str], secs: u64) -> Output {
    let mut child = Command::new(crate::common::bin())
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("nearmiss runs");
    let start = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > Duration::from_secs(secs) {
            let _ = child.kill();
            let o = child.wait_with_output().expect("output");
            panic!(
                "nearmiss {args:?} hung: no exit within {secs} s\nstderr: {}",
                stderr(&o)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().expect("output")
}

/// Asserts a user error: exit 2 and `needle` in the message.
#[track_caller]
fn refused(o: &Output, needle: &str) {
    assert_exit(o, 2);
    let e = stderr(o);
    assert!(e.contains(needle), "expected {needle:?} in:\n{e}");
    assert!(!e.contains("panicked"), "{e}");
}

fn builtin_source(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(format!("{name}.toml"));
    std::fs::read_to_string(path).expect("built-in scenario file")
}

/// Halting Car with `from` replaced by `to` (which must occur), written to `dir/name`.
fn mutated(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let src = builtin_source("halting-car");
    assert!(src.contains(from), "{from:?} not in halting-car.toml");
    let path = dir.join(name);
    std::fs::write(&path, src.replacen(from, to, 1)).unwrap();
    path
}

/// The 1-based line of the first line of `path` containing `needle`.
fn line_of(path: &Path, needle: &str) -> usize {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .position(|l| l.contains(needle))
        .expect("needle in file")
        + 1
}

// ----- class 11: exit code by error type, messages -----

#[test]
fn a_bad_noise_level_says_what_it_must_be_and_exits_2() {
    for sd in ["-1", "1e308", "inf"] {
        let policy = format!("noisy:{sd}:aggressive");
        let o = nearmiss(&[
            "run",
            "--scenario",
            "halting-car",
            "--policy",
            &policy,
            "--episodes",
            "2",
        ]);
        refused(
            &o,
            "the noise level SD must be a number of radians in [0, 1]",
        );
        assert!(!stderr(&o).contains("unknown policy"), "{}", stderr(&o));
    }
}

#[test]
fn an_output_in_a_missing_directory_is_a_user_error_naming_the_path() {
    let dir = scratch("inputs-missing-dir");
    let out = dir.join("no-such-dir").join("scene.png");
    let o = nearmiss(&["render", "--out", out.to_str().unwrap()]);
    refused(&o, "no-such-dir");
    let gif = dir.join("nope").join("ep.gif");
    let o = nearmiss(&[
        "run",
        "--scenario",
        "halting-car",
        "--policy",
        "timid",
        "--episodes",
        "1",
        "--render",
        gif.to_str().unwrap(),
    ]);
    refused(&o, "nope");
}

#[test]
fn an_output_in_a_read_only_directory_is_a_user_error() {
    use std::os::unix::fs::PermissionsExt;
    let dir = scratch("inputs-read-only").join("ro");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o555)).unwrap();
    // Root writes anywhere: then there is nothing to refuse.
    if std::fs::write(dir.join("probe"), b"x").is_ok() {
        eprintln!("skipped: running as root, the directory is writable");
        return;
    }
    let out = dir.join("scene.svg");
    let o = nearmiss(&["render", "--out", out.to_str().unwrap()]);
    refused(&o, "ro");
    let e = stderr(&o).to_lowercase();
    assert!(e.contains("permission denied"), "{e}");
}

#[test]
fn a_binary_control_file_is_a_user_error_with_its_line() {
    let dir = scratch("inputs-binary-csv");
    let csv = dir.join("c.csv");
    std::fs::write(&csv, b"steer,accel\n0.1,1\n\xff\xfe\x00\x81,\x90\n").unwrap();
    let o = nearmiss(&[
        "replay",
        "--init",
        "0,0,0,1",
        "--controls",
        csv.to_str().unwrap(),
    ]);
    refused(&o, "c.csv:3: not UTF-8 text");
}

#[test]
fn run_render_refuses_a_file_name_that_is_not_a_gif() {
    let dir = scratch("inputs-render-ext");
    let png = dir.join("ep.png");
    let o = nearmiss(&[
        "run",
        "--scenario",
        "halting-car",
        "--policy",
        "timid",
        "--episodes",
        "1",
        "--render",
        png.to_str().unwrap(),
    ]);
    refused(&o, "ending in .gif");
    assert!(!png.exists(), "no GIF bytes in a .png");
}

// ----- class 3: every size bounded before allocating -----

#[test]
fn huge_counts_are_refused_with_their_bound() {
    let dir = scratch("inputs-huge-counts");
    let out = dir.join("x");
    let out = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "run",
                "--scenario",
                "merge",
                "--policy",
                "timid",
                "--episodes",
                "18446744073709551615",
            ],
            "from 1 to 10000000",
        ),
        (
            vec![
                "collect",
                "--scenario",
                "merge",
                "--mode",
                "timid",
                "--episodes",
                "99999999999",
                "--out",
                out,
            ],
            "from 1 to 10000000",
        ),
        (
            vec![
                "eval",
                "--scenario",
                "merge",
                "--experts",
                "--methods",
                "timid",
                "--episodes",
                "18446744073709551615",
            ],
            "from 1 to 10000000",
        ),
        (
            vec![
                "train-high-level",
                "--scenario",
                "merge",
                "--experts",
                "--out",
                out,
                "--num-envs",
                "100000000",
            ],
            "from 1 to 1024",
        ),
        (
            vec![
                "train-high-level",
                "--scenario",
                "merge",
                "--experts",
                "--out",
                out,
                "--num-steps",
                "4000000000",
            ],
            "from 1 to 65536",
        ),
        (
            vec![
                "train-high-level",
                "--scenario",
                "merge",
                "--experts",
                "--out",
                out,
                "--num-envs",
                "1024",
                "--num-steps",
                "65536",
            ],
            "at most 1048576",
        ),
        (
            vec![
                "reproduce",
                "--quick",
                "--out",
                out,
                "--eval-episodes",
                "18446744073709551615",
            ],
            "from 1 to 10000000",
        ),
        (
            vec!["render", "--out", "x.gif", "--steps", "4000000000"],
            "from 0 to 20000",
        ),
    ];
    for (args, needle) in cases {
        let o = nearmiss_within(&args, 60);
        assert_ne!(o.status.code(), Some(101), "{args:?} panicked");
        assert_ne!(o.status.code(), Some(134), "{args:?} aborted");
        refused(&o, needle);
    }
}

#[test]
fn train_il_refuses_network_sizes_before_allocating() {
    let dir = scratch("inputs-train-il-sizes");
    let data = dir.join("agg.parquet");
    let o = nearmiss(&[
        "collect",
        "--scenario",
        "halting-car",
        "--mode",
        "aggressive",
        "--episodes",
        "8",
        "--quiet",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    let out = dir.join("model");
    for (flag, value, needle) in [
        ("--trunk-hidden", "1000000000000", "from 1 to 4096"),
        ("--branch-hidden", "1000000000000", "from 1 to 4096"),
        ("--batch-size", "18446744073709551615", "from 1 to 65536"),
        ("--epochs", "18446744073709551615", "from 1 to 100000"),
        ("--learning-rate", "1e308", "a finite number in (0, 1]"),
    ] {
        let o = nearmiss_within(
            &[
                "train-il",
                "--scenario",
                "halting-car",
                "--data",
                data.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--quiet",
                flag,
                value,
            ],
            120,
        );
        refused(&o, needle);
    }
}

#[test]
fn an_empty_observation_list_is_refused_when_the_scenario_loads() {
    let dir = scratch("inputs-empty-observation");
    let file = mutated(
        &dir,
        "empty.toml",
        r#"components = ["ego.y", "ego.vy", "ado.visible", "ado.y", "ado.vy"]"#,
        "components = []",
    );
    let line = line_of(&file, "components = []");
    let o = nearmiss(&["scenarios", "show", file.to_str().unwrap()]);
    refused(
        &o,
        &format!("empty.toml:{line}: observation.components is empty"),
    );
}

// ----- class 10: no NaN or inf in outputs -----

#[test]
fn replay_refuses_non_finite_and_out_of_range_numbers() {
    let dir = scratch("inputs-replay-finite");
    let ok = dir.join("ok.csv");
    std::fs::write(&ok, "steer,accel\n0.1,1\n").unwrap();
    let huge = dir.join("huge.csv");
    std::fs::write(&huge, "steer,accel\n0.1,1\n0,1e308\n").unwrap();
    let ok = ok.to_str().unwrap();
    for (extra, needle) in [
        (vec!["--min-speed", "inf"], "--min-speed"),
        (vec!["--dt", "1e308"], "a time step in seconds"),
        (vec!["--max-speed", "1e308"], "--max-speed"),
    ] {
        let mut args = vec!["replay", "--init", "0,0,0,1", "--controls", ok];
        args.extend(extra);
        let o = nearmiss(&args);
        refused(&o, needle);
        assert!(!stdout(&o).contains("NaN") && !stdout(&o).contains("inf"));
    }
    let o = nearmiss(&[
        "replay",
        "--init",
        "0,0,0,1",
        "--controls",
        huge.to_str().unwrap(),
    ]);
    refused(
        &o,
        "huge.csv:3: column accel: expected a number in [-1000, 1000]",
    );
    assert!(!stdout(&o).contains("inf") && !stdout(&o).contains("NaN"));
}

// ----- class 9: scenario validation -----

#[test]
fn scenarios_that_cannot_start_are_refused_with_file_line_and_reason() {
    let dir = scratch("inputs-scenario-validation");
    let cases = [
        // The ego inside the west building (x from 0 to 16).
        (
            "building.toml",
            "start = [22.0, 10.0]",
            "start = [8.0, 10.0]",
            "start = [8.0",
            "the ego starts inside a building",
        ),
        // The ado car on top of the ego.
        (
            "overlap.toml",
            "start = [22.0, 40.0]",
            "start = [22.0, 11.0]",
            "start = [22.0, 11.0]",
            "starts overlapping the ego",
        ),
        (
            "speeds.toml",
            "max_speed = 10.0",
            "max_speed = 10.0\nmin_speed = 12.0",
            "min_speed = 12.0",
            "min_speed (12) exceeds max_speed (10)",
        ),
        (
            "reaction.toml",
            "stop_speed = 2.0",
            "stop_speed = 2.0\nreaction = -0.5",
            "reaction = -0.5",
            "reaction [-0.5, -0.5] must not be negative",
        ),
        (
            "route.toml",
            "route = [[22.0, 0.0], [22.0, 130.0]]",
            "route = [[22.0, 0.0], [22.0, 0.0], [22.0, 130.0]]",
            "route = [[22.0, 0.0], [22.0, 0.0]",
            "zero-length segment",
        ),
        (
            "dup.toml",
            r#""ado.y", "ado.vy"]"#,
            r#""ado.y", "ado.vy", "ado.vy"]"#,
            "components = ",
            r#"component "ado.vy" is listed twice"#,
        ),
    ];
    for (name, from, to, at, needle) in cases {
        let file = mutated(&dir, name, from, to);
        let line = line_of(&file, at);
        let o = nearmiss(&["scenarios", "show", file.to_str().unwrap()]);
        refused(&o, &format!("{name}:{line}: "));
        refused(&o, needle);
    }
}

#[test]
fn the_built_in_scenarios_still_load() {
    for name in [
        "cross-traffic",
        "halting-car",
        "wrong-direction",
        "unprotected-turn",
        "merge",
    ] {
        let o = nearmiss(&["scenarios", "show", name]);
        assert_exit(&o, 0);
    }
}

// ----- class 8: no hangs -----

#[test]
fn episodes_too_long_to_simulate_are_refused_instead_of_hanging() {
    let dir = scratch("inputs-hang");
    for (name, from, to) in [
        ("tiny-dt.toml", "dt = 0.1", "dt = 1e-300"),
        ("long.toml", "horizon = 40.0", "horizon = 1e12"),
    ] {
        let file = mutated(&dir, name, from, to);
        let o = nearmiss_within(
            &[
                "run",
                "--scenario",
                file.to_str().unwrap(),
                "--policy",
                "timid",
                "--episodes",
                "1",
            ],
            20,
        );
        refused(
            &o,
            &format!("{name}:{}: horizon / dt", line_of(&file, "horizon =")),
        );
        refused(&o, "at most 100000");
    }
}
