//! Every environment variable `grasp` reads, in one place.

/// Log filter for stderr logs (`tracing` `EnvFilter` syntax), e.g. `GRASP_LOG=debug`.
pub const GRASP_LOG: &str = "GRASP_LOG";
/// Folder of the real sample data used by tests and benchmarks (default `../shared/data`).
pub const GRASP_SAMPLE_DATA: &str = "GRASP_SAMPLE_DATA";
/// Any value turns colours off in logs.
pub const NO_COLOR: &str = "NO_COLOR";
