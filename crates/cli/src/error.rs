//! Exit codes: 2 for a user's mistake (bad flag value, bad file, unusable output path), 1 for
//! an internal failure (a bug, a full disk). Neither prints a Rust backtrace.
//!
//! The code is chosen by the error's type, not at the call site: [`report`] walks the error's
//! chain and asks the first typed error it recognises — a CLI-level [`UserError`], one of the
//! libraries' error enums (each knows with `is_user_error` whether it is the user's), or a bare
//! I/O error — so a library error keeps its own message and causes all the way to the user.
//! (Figure errors reach the binary only inside a `StudyError`, which asks them.)

use std::process::ExitCode;

/// An error caused by the user's input, found by the CLI itself; reported with exit code 2.
#[derive(Debug)]
pub struct UserError(pub String);

impl std::fmt::Display for UserError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UserError {}

/// Returns early with a [`UserError`].
#[macro_export]
macro_rules! user_bail {
    ($($arg:tt)*) => {
        return Err(anyhow::Error::new($crate::error::UserError(format!($($arg)*))))
    };
}

/// Whether one error of the chain is the user's: `Some` if its type is one this binary knows.
fn classify(cause: &(dyn std::error::Error + 'static)) -> Option<bool> {
    macro_rules! typed {
        ($($t:ty),* $(,)?) => {
            $(if let Some(e) = cause.downcast_ref::<$t>() {
                return Some(e.is_user_error());
            })*
        };
    }
    if cause.downcast_ref::<UserError>().is_some() {
        return Some(true);
    }
    typed!(
        nearmiss_output::OutputError,
        nearmiss_sim::SimError,
        nearmiss_sim::render::RenderError,
        nearmiss_scenarios::SpecError,
        nearmiss_scenarios::EnvError,
        nearmiss_scenarios::PolicyNameError,
        nearmiss_demos::DemosError,
        nearmiss_learn::LearnError,
        nearmiss_hreil::ModelError,
        nearmiss_hreil::PolicyError,
        nearmiss_hreil::high_level::HighLevelError,
        nearmiss_hreil::evaluation::EvalError,
        nearmiss_hreil::high_level_policy::HighLevelModelError,
        nearmiss_study::StudyError,
        nearmiss_study::imitation::ImitationError,
        nearmiss_serve::ServeError,
        nearmiss_survey::StoreError,
        nearmiss_survey::DesignError,
        nearmiss_survey::ExportError,
    );
    if let Some(io) = cause.downcast_ref::<std::io::Error>() {
        return Some(nearmiss_output::io_is_user_error(io));
    }
    None
}

/// The exit code for `e`: the outermost recognised error decides (it knows its causes);
/// anything unrecognised is internal.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    match e.chain().find_map(classify) {
        Some(true) => 2,
        _ => 1,
    }
}

/// Prints the error chain and picks the exit code.
pub fn report(e: &anyhow::Error) -> ExitCode {
    if is_broken_pipe(e) {
        return ExitCode::SUCCESS;
    }
    let mut said = e.to_string();
    eprintln!("error: {said}");
    for cause in e.chain().skip(1) {
        // Typed errors often quote their cause already ("PATH: Permission denied"): skip it.
        let text = cause.to_string();
        if !said.contains(&text) {
            eprintln!("  caused by: {text}");
            said.push_str(&text);
        }
    }
    ExitCode::from(exit_code(e))
}

/// The last panic's message and place, kept by the hook for [`catch_panics`].
static LAST_PANIC: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// Replaces the default panic message ("thread 'main' panicked at …", then exit 101) with a
/// hook that only records it: a panic a library catches (the Parquet decoder's, on a corrupt
/// file) then prints nothing, and one nobody catches is reported by [`catch_panics`] as the
/// internal error it is. With `RUST_BACKTRACE` set, the default message is printed as well.
pub fn quiet_panics() {
    let default = std::panic::take_hook();
    let verbose = std::env::var_os("RUST_BACKTRACE").is_some_and(|v| v != "0");
    std::panic::set_hook(Box::new(move |info| {
        let payload = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(no message)".into());
        let place = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        *LAST_PANIC.lock().unwrap_or_else(|p| p.into_inner()) = Some(format!("{payload}{place}"));
        if verbose {
            default(info);
        }
    }));
}

/// Runs the command; a panic that reaches here (a bug, whatever the input) becomes an internal
/// error with exit code 1 and a message saying so, never exit 101.
pub fn catch_panics(run: impl FnOnce() -> anyhow::Result<()>) -> anyhow::Result<()> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(result) => result,
        Err(_) => {
            let what = LAST_PANIC
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .take()
                .unwrap_or_else(|| "(no message)".into());
            Err(anyhow::anyhow!(
                "internal error (a bug in nearmiss, not your input's fault; please report it with the command you ran): {what}"
            ))
        }
    }
}

/// `nearmiss replay … | head` closes stdout early; that is not an error.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Error, ErrorKind};

    #[test]
    fn the_type_decides_the_exit_code() {
        let denied = nearmiss_learn::LearnError::Io {
            path: "out/model.json".into(),
            source: Error::from(ErrorKind::PermissionDenied),
        };
        assert_eq!(exit_code(&anyhow::Error::new(denied)), 2);
        let full = nearmiss_learn::LearnError::Io {
            path: "out/model.json".into(),
            source: Error::from_raw_os_error(28),
        };
        assert_eq!(exit_code(&anyhow::Error::new(full)), 1);
        // Context on top keeps the typed cause's verdict.
        let spec = nearmiss_scenarios::Scenario::load("no-such-scenario").unwrap_err();
        assert_eq!(exit_code(&anyhow::Error::new(spec).context("loading")), 2);
        assert_eq!(exit_code(&anyhow::anyhow!("a bug")), 1);
        let user = anyhow::Error::new(UserError("bad flag".into()));
        assert_eq!(exit_code(&user), 2);
        // A study wrapping a full disk is internal.
        let study = nearmiss_study::StudyError::Io {
            path: "runs/x".into(),
            source: Error::from(ErrorKind::StorageFull),
        };
        assert_eq!(exit_code(&anyhow::Error::new(study)), 1);
    }
}
