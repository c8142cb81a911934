//! The crate's integration tests as one test binary: one link instead of one per file
//! (each links the whole dependency graph; 41 such binaries took 3.2 GB of a CI disk).
//! Each file stays a module of its own; helpers several of them use are declared once, below.

mod committed_output;
mod cornell;
mod fuzz;
mod graspnet;
mod jacquard;

// Helpers shared by several of the modules above.
#[path = "common/mod.rs"]
mod common;
