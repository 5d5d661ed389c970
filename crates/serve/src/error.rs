//! Typed errors, and how each reaches a browser: a JSON body `{"error": message}` with a status
//! that says whose fault it was.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use std::path::PathBuf;

/// What went wrong in the web app.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A request the app cannot take (bad value, unknown name): the client's.
    #[error("{0}")]
    BadRequest(String),
    /// Nothing by that name.
    #[error("{0}")]
    NotFound(String),
    /// The request conflicts with what is stored (an answer already given differently, an
    /// episode saved meanwhile by another session).
    #[error("{0}")]
    Conflict(String),
    /// The admin token is missing or wrong.
    #[error("this page needs the admin token that `nearmiss serve --public` printed at start (?token=…)")]
    Forbidden,
    /// A file the app was given cannot be used.
    #[error("{path}: {message}")]
    Input {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Writing an output failed.
    #[error(transparent)]
    Output(#[from] nearmiss_output::OutputError),
    /// Writing the demonstrations failed.
    #[error(transparent)]
    Demos(#[from] nearmiss_demos::DemosError),
    /// A scenario could not be loaded.
    #[error(transparent)]
    Scenario(#[from] nearmiss_scenarios::SpecError),
    /// Something of ours failed (a database, a worker thread).
    #[error("internal error: {0}")]
    Internal(String),
    /// The server could not start.
    #[error("cannot listen on {address}: {source}")]
    Bind {
        /// The address.
        address: String,
        /// The cause.
        source: std::io::Error,
    },
}

impl ServeError {
    /// Whether the user (the command's flags and files, or a browser's request) caused it.
    pub fn is_user_error(&self) -> bool {
        match self {
            ServeError::BadRequest(_)
            | ServeError::NotFound(_)
            | ServeError::Conflict(_)
            | ServeError::Forbidden
            | ServeError::Input { .. }
            | ServeError::Bind { .. } => true,
            ServeError::Io { source, .. } => nearmiss_output::io_is_user_error(source),
            ServeError::Output(e) => e.is_user_error(),
            ServeError::Demos(e) => e.is_user_error(),
            ServeError::Scenario(_) => true,
            ServeError::Internal(_) => false,
        }
    }

    fn status(&self) -> StatusCode {
        match self {
            ServeError::BadRequest(_) | ServeError::Input { .. } | ServeError::Scenario(_) => {
                StatusCode::BAD_REQUEST
            }
            ServeError::NotFound(_) => StatusCode::NOT_FOUND,
            ServeError::Conflict(_) => StatusCode::CONFLICT,
            ServeError::Forbidden => StatusCode::FORBIDDEN,
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl IntoResponse for ServeError {
    fn into_response(self) -> Response {
        let status = self.status();
        let body = serde_json::json!({ "error": self.to_string() });
        (status, axum::Json(body)).into_response()
    }
}

/// A `Result` of the web app.
pub type Result<T, E = ServeError> = std::result::Result<T, E>;
