//! The hostile-input suite: what a careless or hostile user can type or do, one module per
//! class of failure (see issue 16). Every test runs the real binary (`NEARMISS_BIN` overrides
//! which), so the suite can be pointed at an older build to see it fail there.

#[path = "../common/mod.rs"]
mod common;

mod data;
mod inputs;
mod writers;
