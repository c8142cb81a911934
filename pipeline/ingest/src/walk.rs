//! Recursive, sorted directory listing.

use std::fs;
use std::path::{Path, PathBuf};

use crate::IngestError;

/// Deepest folder nesting followed below the root (guards against symlink loops).
const MAX_DEPTH: usize = 32;

/// All regular files under `root` (following symlinks), sorted by path.
pub(crate) fn files(root: &Path) -> Result<Vec<PathBuf>, IngestError> {
    let mut out = Vec::new();
    visit(root, 0, &mut out)?;
    out.sort();
    Ok(out)
}

fn visit(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<(), IngestError> {
    let entries = fs::read_dir(dir).map_err(|e| IngestError::io(dir, e))?;
    let mut paths = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| IngestError::io(dir, e))?;
        paths.push(entry.path());
    }
    paths.sort();
    for path in paths {
        // `metadata` follows symlinks; a dangling link is ignored.
        let Ok(meta) = fs::metadata(&path) else {
            continue;
        };
        if meta.is_dir() {
            if depth < MAX_DEPTH {
                visit(&path, depth + 1, out)?;
            }
        } else if meta.is_file() {
            out.push(path);
        }
    }
    Ok(())
}

/// The file name of `path` as UTF-8 (empty when it is not).
pub(crate) fn name(path: &Path) -> &str {
    path.file_name().and_then(|n| n.to_str()).unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_recursively_sorted() {
        let dir = tempfile::tempdir().unwrap();
        fs::create_dir_all(dir.path().join("b/c")).unwrap();
        fs::write(dir.path().join("b/c/z.txt"), "").unwrap();
        fs::write(dir.path().join("a.txt"), "").unwrap();
        fs::write(dir.path().join("b/y.txt"), "").unwrap();
        let got = files(dir.path()).unwrap();
        let rel: Vec<String> = got
            .iter()
            .map(|p| crate::rel_string(p, dir.path()))
            .collect();
        assert_eq!(rel, ["a.txt", "b/c/z.txt", "b/y.txt"]);
    }
}
