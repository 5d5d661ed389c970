//! Helpers shared by the CLI's integration tests.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The binary under test: `NEARMISS_BIN` if set (to run these tests against another build, e.g.
/// to check that a regression test fails on an older commit), else the one cargo built.
pub fn bin() -> PathBuf {
    std::env::var_os("NEARMISS_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_nearmiss")))
}

/// Runs the `nearmiss` binary with `args`.
pub fn nearmiss(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("nearmiss runs")
}

/// The run's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The run's standard output as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A fresh, empty directory under the system's temp directory, unique to this test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nearmiss-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch directory");
    dir
}

/// Asserts that `o` exited with `code`, showing its output otherwise.
#[track_caller]
pub fn assert_exit(o: &Output, code: i32) {
    assert_eq!(
        o.status.code(),
        Some(code),
        "expected exit {code}\nstdout: {}\nstderr: {}",
        stdout(o),
        stderr(o)
    );
}
