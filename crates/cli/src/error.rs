//! Exit codes: 2 for a user's mistake (bad flag value, bad file), 1 for an internal failure.
//! Neither prints a Rust backtrace.

use std::process::ExitCode;

/// An error caused by the user's input; reported with exit code 2.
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

/// Prints the error chain and picks the exit code.
pub fn report(e: &anyhow::Error) -> ExitCode {
    if is_broken_pipe(e) {
        return ExitCode::SUCCESS;
    }
    eprintln!("error: {e}");
    for cause in e.chain().skip(1) {
        eprintln!("  caused by: {cause}");
    }
    let users = |c: &(dyn std::error::Error + 'static)| {
        c.downcast_ref::<UserError>().is_some()
            || c.downcast_ref::<nearmiss_output::OutputError>()
                .is_some_and(|o| o.is_user_error())
    };
    if e.chain().any(users) {
        ExitCode::from(2)
    } else {
        ExitCode::from(1)
    }
}

/// `nearmiss replay … | head` closes stdout early; that is not an error.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
