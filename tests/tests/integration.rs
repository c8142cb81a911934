//! The crate's integration tests as one test binary: one link instead of one per file
//! (each links the whole dependency graph; 41 such binaries took 3.2 GB of a CI disk).
//! Each file stays a module of its own.

mod interop_engines;
mod interop_python;
mod layers;
