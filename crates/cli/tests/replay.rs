//! `nearmiss replay` against CARLO reference trajectories, and its error contract.
//!
//! The fixtures come from `tests/carlo_reference/carlo_reference.py --write-fixtures`, which
//! evaluates CARLO's update equations with numpy.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn nearmiss(args: &[&str], stdin: Option<&str>) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_nearmiss"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("nearmiss runs");
    let input = stdin.unwrap_or("").to_string();
    let mut pipe = child.stdin.take().unwrap();
    std::thread::spawn(move || {
        let _ = pipe.write_all(input.as_bytes());
    });
    child.wait_with_output().unwrap()
}

fn table(csv: &str) -> Vec<Vec<f64>> {
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,x,y,heading,speed"));
    lines
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect()
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/carlo")
}

#[test]
fn agrees_with_carlo_to_1e_9_over_200_steps() {
    let mut cases = 0;
    for entry in std::fs::read_dir(fixtures()).unwrap() {
        let path = entry.unwrap().path();
        let Some(name) = path
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .strip_suffix(".args")
        else {
            continue;
        };
        let args = std::fs::read_to_string(&path).unwrap();
        let mut argv: Vec<&str> = vec!["replay", "--controls"];
        let controls = fixtures().join(format!("{name}.controls.csv"));
        let controls = controls.to_str().unwrap().to_string();
        argv.push(&controls);
        argv.extend(args.lines());
        let out = nearmiss(&argv, None);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ours = table(&String::from_utf8(out.stdout).unwrap());
        let expected =
            std::fs::read_to_string(fixtures().join(format!("{name}.expected.csv"))).unwrap();
        let reference = table(&expected);
        assert_eq!(ours.len(), 201, "{name}: initial row + 200 ticks");
        assert_eq!(ours.len(), reference.len());
        for (k, (a, b)) in ours.iter().zip(&reference).enumerate() {
            for c in 0..5 {
                let mut d = (a[c] - b[c]).abs();
                if c == 3 {
                    d = d.min(std::f64::consts::TAU - d);
                }
                assert!(
                    d <= 1e-9,
                    "{name}: row {k} column {c}: {} vs {}",
                    a[c],
                    b[c]
                );
            }
        }
        cases += 1;
    }
    assert!(cases >= 8, "found {cases} fixture cases");
}

#[test]
fn contract_shape_and_round_trip() {
    let out = nearmiss(
        &["replay", "--init", "0,0,0,5", "--controls", "-"],
        Some("steer,accel\n0,0.06\n0,0.06\n"),
    );
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(
        rows,
        [
            "t,x,y,heading,speed",
            "0,0,0,0,5",
            "0.1,0.5,0,0,5",
            "0.2,1,0,0,5"
        ]
    );
}

#[test]
fn bad_inputs_exit_2_and_name_the_line() {
    let cases = [
        ("steer\n0.1\n", "<stdin>", "1: missing column accel"),
        (
            "steer,accel\n0.1,2\n0.2,fast\n",
            "",
            ":3: column accel: expected a number",
        ),
        (
            "steer,accel\n0.1,NaN\n",
            "",
            ":2: column accel: expected a finite number",
        ),
    ];
    for (csv, _, needle) in cases {
        let out = nearmiss(
            &["replay", "--init", "0,0,0,0", "--controls", "-"],
            Some(csv),
        );
        assert_eq!(out.status.code(), Some(2), "{csv:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{err}");
        assert!(
            !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
            "{err}"
        );
    }
    let out = nearmiss(
        &["replay", "--init", "0,0,0", "--controls", "-"],
        Some("steer,accel\n"),
    );
    assert_eq!(out.status.code(), Some(2));
    let out = nearmiss(
        &[
            "replay",
            "--init",
            "0,0,0,0",
            "--controls",
            "/nonexistent.csv",
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot open /nonexistent.csv"));
}
