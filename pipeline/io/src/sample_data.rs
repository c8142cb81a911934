//! Where the real public samples are for tests and examples (`../shared/data` beside the
//! repository, described by its `PROVENANCE.md`), and the rule for when they are missing:
//! under `CI` a test that needs them fails; elsewhere it is skipped with a notice on stderr.

use std::path::PathBuf;

/// The environment variable that overrides the sample-data folder.
pub const ENV_VAR: &str = "GRASP_SAMPLE_DATA";

/// `$GRASP_SAMPLE_DATA`, else `shared/data` beside the repository.
pub fn dir() -> PathBuf {
    std::env::var_os(ENV_VAR).map_or_else(
        || PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data")),
        PathBuf::from,
    )
}

/// `rel` under [`dir`], when it exists. When it does not: panics if `CI` is set, else prints
/// a notice and returns `None` (the caller then skips).
pub fn find(rel: &str) -> Option<PathBuf> {
    let p = dir().join(rel);
    if p.exists() {
        return Some(p);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "sample data `{}` is missing (set {ENV_VAR}); CI requires it",
        p.display()
    );
    eprintln!(
        "notice: sample data `{}` is missing (set {ENV_VAR}); skipped",
        p.display()
    );
    None
}

/// [`dir`] itself when `rel` is found under it (see [`find`]), for tests that read many files.
pub fn root_with(rel: &str) -> Option<PathBuf> {
    find(rel).map(|_| dir())
}
