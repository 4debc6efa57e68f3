//! Cross-crate integration tests, one test binary with a module per feature.

mod cli;
mod exec;
mod policy;
mod solver;
