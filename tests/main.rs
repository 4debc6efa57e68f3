//! Cross-crate integration tests, one test binary with a module per feature.

#![forbid(unsafe_code)]

mod cli;
mod corpus;
mod exec;
mod hardening;
mod policy;
mod quadrotor;
mod solver;
