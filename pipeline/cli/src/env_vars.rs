//! Every environment variable `grasp` reads, in one place.

/// Log filter for stderr logs (`tracing` `EnvFilter` syntax), e.g. `GRASP_LOG=debug`.
pub const GRASP_LOG: &str = "GRASP_LOG";
/// Folder of the real sample data used by tests and benchmarks (default `../shared/data`).
pub const GRASP_SAMPLE_DATA: &str = "GRASP_SAMPLE_DATA";
/// Any value turns colours off in logs.
pub const NO_COLOR: &str = "NO_COLOR";
/// The workspace of `grasp run` and `grasp status` when `-w` is not given (a folder, or an
/// object-store URL such as `s3://bucket/prefix`); read by clap.
pub const GRASP_WORKSPACE: &str = "GRASP_WORKSPACE";
/// Where the local cache of object-store workspaces lives (default `$XDG_CACHE_HOME/grasp`,
/// else `~/.cache/grasp`); read by `grasp_io::workspace::cache_dir_for`.
#[allow(dead_code, reason = "listed here, read by grasp-io or object_store")]
pub const GRASP_CACHE_DIR: &str = grasp_io::workspace::CACHE_ENV;
/// Seconds an object-store lock or shard lease lasts unrenewed (default 120);
/// `grasp_io::remote::LEASE_ENV`.
#[allow(dead_code, reason = "listed here, read by grasp-io or object_store")]
pub const GRASP_LOCK_LEASE_S: &str = grasp_io::remote::LEASE_ENV;
/// For the kill tests only: stop at a commit step (`part-upload`, `manifest-put`);
/// `grasp_io::remote::PAUSE_ENV`.
#[allow(dead_code, reason = "listed here, read by grasp-io or object_store")]
pub const GRASP_TEST_PAUSE_AT: &str = grasp_io::remote::PAUSE_ENV;
/// An object store's own variables, read by `object_store`'s builders (`from_env`): for S3
/// `AWS_ACCESS_KEY_ID`, `AWS_SECRET_ACCESS_KEY`, `AWS_SESSION_TOKEN`, `AWS_REGION`,
/// `AWS_ENDPOINT` (a non-AWS server), `AWS_ALLOW_HTTP`; for GCS `GOOGLE_SERVICE_ACCOUNT` (and
/// `GOOGLE_APPLICATION_CREDENTIALS`); for Azure `AZURE_STORAGE_ACCOUNT_NAME`,
/// `AZURE_STORAGE_ACCOUNT_KEY` and the other `AZURE_*`.
#[allow(dead_code, reason = "listed here, read by grasp-io or object_store")]
pub const OBJECT_STORE_PREFIXES: [&str; 3] = ["AWS_", "GOOGLE_", "AZURE_"];
