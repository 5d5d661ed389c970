//! Helpers shared by the CLI's integration tests.

use std::process::{Command, Output};

/// Runs the built `nearmiss` binary with `args`.
pub fn nearmiss(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nearmiss"))
        .args(args)
        .output()
        .expect("nearmiss runs")
}

/// The run's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
