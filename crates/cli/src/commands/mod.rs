//! One module per subcommand.

pub mod bench;
pub mod bench_camera;
pub mod bench_camera_policy;
pub mod collect;
pub mod eval;
pub mod render;
pub mod render_camera;
pub mod replay;
pub mod reproduce;
pub mod run;
pub mod scenarios;
pub mod serve;
pub mod stress;
pub mod summarize;
pub mod survey;
pub mod train_high_level;
pub mod train_il;
