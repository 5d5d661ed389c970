//! # nearmiss-serve
//!
//! `nearmiss serve`: one local web app with three pages —
//! - `/drive`: a person drives any scenario with the keyboard or a gamepad, in real time (or
//!   slowed down), and every finished episode becomes a human demonstration that `nearmiss
//!   train-il` reads unchanged ([`drive`], [`human`]);
//! - `/replay`: recorded episodes of a run, re-simulated step by step, two methods side by side
//!   ([`replay`]);
//! - `/survey/ID`: the paper's user study — consent, instructions, each trajectory rated on a
//!   Likert scale in an order of each participant's own, attention checks, a completion code
//!   ([`survey`], over the `nearmiss-survey` crate's store).
//!
//! The pages are plain HTML and JavaScript embedded in the binary ([`assets`]); they draw the
//! simulator's own display list on a canvas ([`frame`]). The server is axum on tokio; what is
//! slow or blocking (SQLite, files, re-simulation) runs on tokio's blocking threads.

pub mod app;
mod assets;
pub mod bench;
pub mod drive;
mod error;
pub mod frame;
pub mod human;
pub mod replay;
pub mod survey;

pub use app::{Config, Server};
pub use error::{Result, ServeError};
