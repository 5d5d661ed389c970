//! The H-ReIL study's figures, drawn with plotters as PNG and SVG.
//!
//! Each function takes plain data (the structs in this crate, serde-serialisable) and a path
//! *stem*, and writes `<stem>.png` and `<stem>.svg`. Both are rendered in memory, then each is
//! written to a temporary file in the same directory and renamed into place; the directory is
//! created if missing. Odd data (NaN, infinities, empty series, a single point) is drawn as
//! "n/a" or left out, never a panic.
//!
//! | function | the paper's figure | canvas (px) |
//! | --- | --- | --- |
//! | [`method_bars`] | per-scenario reward / collision rate / completion time bars | 1200 × 400 |
//! | [`speed_profile`] | velocity vs position (Halting Car, Wrong Direction) | 800 × 500, more for several panels |
//! | [`trajectory`] | ego and ado positions per time step, coloured by mode | 800 × 500 |
//! | [`completion_curve`] | completion rate vs time limit (Cross Traffic) | 800 × 500 |
//! | [`learning_curve`] | PPO learning curves | 800 × 500 |
//! | [`failure_map`] | where in parameter space a policy fails (a stress run) | 800 × 600 |
//! | [`rating_bars`] | mean rating per method with 95 % intervals (the user study) | 800 × 500 |
//! | [`camera_sheet`] | the top view beside what each camera sees (PNG only) | rows of 336-px panels |
//!
//! Colours are fixed per method name in every figure ([`method_colour`]): H-ReIL blue, IL
//! orange, Aggressive red, Timid green, Random purple; modes named `aggressive` and `timid` get
//! the same red and green as in the paper.
//!
//! ```no_run
//! use nearmiss_figures::{method_bars, MethodStats};
//! let methods = vec![MethodStats::drawn(
//!     "hreil",
//!     (12.0, 1.5), // mean reward ± 95 % half-width
//!     0.04,        // collision rate, a fraction; drawn as 4 %
//!     13.2,        // completion time, seconds
//!     0.97,        // success rate
//!     100,         // episodes
//! )];
//! method_bars("cross-traffic", &methods, "runs/demo/figures/cross-traffic-bars".as_ref())?;
//! # Ok::<(), nearmiss_figures::FigureError>(())
//! ```
//!
//! Text is drawn with DejaVu Sans bundled in the crate (`fonts/`, with its licence) through
//! plotters' `ab_glyph` feature, so no system font, fontconfig or freetype is needed. plotters'
//! `ttf` feature must stay off in the workspace: with it, plotters would look fonts up through
//! the system instead.

#![warn(missing_docs)]

mod bars;
mod completion;
mod data;
mod failures;
mod layout;
mod learning;
mod output;
mod raster;
mod ratings;
mod sheet;
mod speed;
mod style;
mod trajectory;

pub use bars::method_bars;
pub use completion::completion_curve;
pub use data::{
    CompletionSeries, LearningSeries, MethodStats, ProfilePoint, RatingBar, RatingChart, Rect,
    SpeedRun, TrajectoryScene, NO_MODE,
};
pub use failures::failure_map;
pub use learning::learning_curve;
pub use output::FigureError;
pub use ratings::rating_bars;
pub use sheet::{camera_sheet, sheet_pixels, Panel, SheetRow, PANEL_HEIGHT};
pub use speed::speed_profile;
pub use style::{display_name, method_colour};
pub use trajectory::trajectory;
