//! The integration tests, in one test crate (each crate under `tests/` links
//! the whole library, Rerun included, again): process-level tests of the
//! binary, end-to-end filter and replay runs, recordings against the
//! reference Python tools, third-party files.

mod batch;
mod calibrate;
mod cli;
mod common;
mod eval;
mod evo;
mod explain;
mod filter;
mod fuzz;
mod kernels;
mod map;
mod real_bags;
mod recordings;
mod replay;
mod third_party;
