//! One module per subcommand.

pub mod bench;
pub mod collect;
pub mod render;
pub mod replay;
pub mod run;
pub mod scenarios;
pub mod train_il;
