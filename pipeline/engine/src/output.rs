//! A stage's output folder as the engine sees it: its tables (folders of Parquet parts named
//! after a registered table) and other files, and the content digest of a committed version.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use grasp_io::{IoError, list_parts, row_count};

pub(crate) fn io_err(op: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> IoError {
    IoError::io(op, path)
}

/// BLAKE3 over a committed version's files: each relative path, its length and its bytes, in
/// path order, so equal outputs have equal digests whatever the run.
pub(crate) fn content_digest(dir: &Path) -> Result<String, IoError> {
    let mut files = Vec::new();
    collect_files(dir, dir, &mut files);
    files.sort();
    let mut h = blake3::Hasher::new();
    for rel in &files {
        let path = dir.join(rel);
        let mut file = fs::File::open(&path).map_err(io_err("reading", &path))?;
        let len = file.metadata().map_err(io_err("reading", &path))?.len();
        h.update(rel.as_bytes());
        h.update(&[0]);
        h.update(&len.to_le_bytes());
        std::io::copy(&mut file, &mut h).map_err(io_err("reading", &path))?;
    }
    Ok(h.finalize().to_hex().to_string())
}

/// The tables (any registered table's folder with parts, with its row count) and the other
/// files of a stage's output folder.
pub(crate) fn scan_output(
    dir: &Path,
    tables_known: &[grasp_schema::TableDef],
) -> Result<(BTreeMap<String, u64>, Vec<String>), IoError> {
    let mut tables = BTreeMap::new();
    let mut files = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok((tables, files));
    };
    let mut entries: Vec<_> = entries.flatten().collect();
    entries.sort_by_key(fs::DirEntry::file_name);
    for entry in entries {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir()
            && tables_known.iter().any(|t| t.name == name)
            && !list_parts(&path)?.is_empty()
        {
            tables.insert(name, row_count(&path)?);
        } else {
            collect_files(dir, &path, &mut files);
        }
    }
    Ok((tables, files))
}

fn collect_files(root: &Path, path: &Path, out: &mut Vec<String>) {
    if path.is_dir() {
        let mut entries: Vec<_> = fs::read_dir(path)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .collect();
        entries.sort();
        for p in entries {
            collect_files(root, &p, out);
        }
    } else if let Ok(rel) = path.strip_prefix(root) {
        out.push(rel.display().to_string());
    }
}
