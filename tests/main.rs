//! Cross-crate integration tests, one test binary with a module per feature.

mod policy;
mod solver;
