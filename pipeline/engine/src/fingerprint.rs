//! Canonical JSON and fingerprints.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

/// JSON with object keys sorted at every level, whatever `serde_json`'s map order is, so that
/// fingerprints do not depend on the order keys were written in.
pub fn canonical_json(v: &Value) -> String {
    let mut out = String::new();
    write_canonical(v, &mut out);
    out
}

fn write_canonical(v: &Value, out: &mut String) {
    match v {
        Value::Object(map) => {
            let mut keys: Vec<_> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                write_canonical(&map[k], out);
            }
            out.push('}');
        }
        Value::Array(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(item, out);
            }
            out.push(']');
        }
        other => out.push_str(&other.to_string()),
    }
}

/// BLAKE3 of canonical JSON, as 32 hex digits.
pub fn fingerprint_of(v: &Value) -> String {
    blake3::hash(canonical_json(v).as_bytes()).to_hex()[..32].to_owned()
}

/// Digest of external source files: for every file under `paths`, the index of its root in
/// `paths`, its path relative to that root, and the BLAKE3 of its bytes, sorted.
///
/// Contents, not modification times: a fresh clone, a re-copied dataset or `touch` leaves
/// the digest (and every cached stage) as it was; the first version hashed size and mtime,
/// and a re-copied `../shared/data` reran a 35-minute study from scratch. Neither is the
/// folder the pipeline was started from part of it, only the roots' order. Hashing is
/// made cheap by `cache`, DVC's way: a file whose size and mtime match its cached entry
/// keeps its cached hash.
pub fn source_digest(paths: &[std::path::PathBuf], cache: &mut HashCache) -> Option<String> {
    if paths.is_empty() {
        return None;
    }
    let mut entries = Vec::new();
    for (i, root) in paths.iter().enumerate() {
        walk(i, root, root, cache, &mut entries);
    }
    entries.sort();
    let mut hasher = blake3::Hasher::new();
    for e in &entries {
        hasher.update(e.as_bytes());
        hasher.update(b"\n");
    }
    Some(hasher.finalize().to_hex()[..32].to_owned())
}

fn walk(index: usize, root: &Path, path: &Path, cache: &mut HashCache, out: &mut Vec<String>) {
    let rel = path.strip_prefix(root).unwrap_or(path);
    let Ok(meta) = std::fs::metadata(path) else {
        out.push(format!("{index}\t{}\tmissing", rel.display()));
        return;
    };
    if meta.is_dir() {
        let Ok(entries) = std::fs::read_dir(path) else {
            out.push(format!("{index}\t{}\tunreadable", rel.display()));
            return;
        };
        for entry in entries.flatten() {
            walk(index, root, &entry.path(), cache, out);
        }
    } else {
        let hash = cache
            .hash(path, &meta)
            .unwrap_or_else(|| "unreadable".to_owned());
        out.push(format!("{index}\t{}\t{hash}", rel.display()));
    }
}

/// Content hashes of source files by absolute path, valid while a file's size and mtime are
/// unchanged; kept in the workspace (`.grasp/source-hashes.tsv`) between runs. A cache, not
/// a record: a missing or unreadable file only costs hashing again.
#[derive(Debug, Default)]
pub struct HashCache {
    path: Option<std::path::PathBuf>,
    entries: std::collections::BTreeMap<std::path::PathBuf, (u64, u128, String)>,
    changed: bool,
}

impl HashCache {
    /// The cache at `path` (empty if absent or unreadable).
    pub fn load(path: std::path::PathBuf) -> HashCache {
        let mut entries = std::collections::BTreeMap::new();
        if let Ok(text) = std::fs::read_to_string(&path) {
            for line in text.lines() {
                let mut f = line.splitn(4, '\t');
                if let (Some(len), Some(mtime), Some(hash), Some(file)) =
                    (f.next(), f.next(), f.next(), f.next())
                    && let (Ok(len), Ok(mtime)) = (len.parse(), mtime.parse())
                {
                    entries.insert(file.into(), (len, mtime, hash.to_owned()));
                }
            }
        }
        HashCache {
            path: Some(path),
            entries,
            changed: false,
        }
    }

    /// The BLAKE3 (hex) of a file's bytes, from the cache when its size and mtime match.
    fn hash(&mut self, path: &Path, meta: &std::fs::Metadata) -> Option<String> {
        let key = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        if let Some((len, t, h)) = self.entries.get(&key)
            && *len == meta.len()
            && *t == mtime
        {
            return Some(h.clone());
        }
        let mut hasher = blake3::Hasher::new();
        hasher.update_reader(std::fs::File::open(path).ok()?).ok()?;
        let h = hasher.finalize().to_hex().to_string();
        self.entries.insert(key, (meta.len(), mtime, h.clone()));
        self.changed = true;
        Some(h)
    }

    /// Writes the cache back if it changed (write to a temporary file, then rename), into a
    /// workspace that exists: planning alone (`grasp status` of a pipeline never run) creates
    /// no workspace. Failure is only logged: the next plan hashes again.
    pub fn save(&self) {
        let Some(path) = &self.path else { return };
        let workspace_exists = path
            .parent()
            .and_then(Path::parent)
            .is_some_and(Path::is_dir);
        if !self.changed || !workspace_exists {
            return;
        }
        let mut text = String::new();
        for (file, (len, mtime, hash)) in &self.entries {
            // Tabs and newlines in a path would break the line format: such files are simply
            // not cached.
            let f = file.to_string_lossy();
            if !f.contains(['\t', '\n']) {
                let _ = writeln!(text, "{len}\t{mtime}\t{hash}\t{f}");
            }
        }
        let tmp = path.with_extension(format!("tsv.{}.tmp", std::process::id()));
        let result = path
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .and_then(|()| std::fs::write(&tmp, text))
            .and_then(|()| std::fs::rename(&tmp, path));
        if let Err(e) = result {
            tracing::debug!("cannot save the source hash cache {}: {e}", path.display());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn key_order_does_not_matter() {
        let a = json!({"b": 1, "a": {"y": [1, 2], "x": "s"}});
        let b: Value = serde_json::from_str(r#"{"a": {"x": "s", "y": [1, 2]}, "b": 1}"#).unwrap();
        assert_eq!(canonical_json(&a), r#"{"a":{"x":"s","y":[1,2]},"b":1}"#);
        assert_eq!(fingerprint_of(&a), fingerprint_of(&b));
        assert_ne!(
            fingerprint_of(&a),
            fingerprint_of(&json!({"b": 2, "a": {"y": [1, 2], "x": "s"}}))
        );
    }

    /// Regression: the digest followed mtimes, so re-copying a dataset reran every stage that
    /// read it. Now `touch` and a copy elsewhere keep it; a changed byte or a new file does not;
    /// the cache gives the same digest as hashing afresh.
    #[test]
    fn source_digest_follows_contents_not_times_or_places() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a");
        std::fs::create_dir_all(a.join("sub")).unwrap();
        std::fs::write(a.join("x.txt"), "one").unwrap();
        std::fs::write(a.join("sub/y.txt"), "two").unwrap();
        let cache_path = dir.path().join(".grasp/source-hashes.tsv");
        let mut cache = HashCache::load(cache_path.clone());
        let d0 = source_digest(std::slice::from_ref(&a), &mut cache).unwrap();
        cache.save();
        assert!(cache_path.exists());
        let mut elsewhere = HashCache::load(dir.path().join("no-workspace/.grasp/h.tsv"));
        source_digest(std::slice::from_ref(&a), &mut elsewhere);
        elsewhere.save();
        assert!(
            !dir.path().join("no-workspace").exists(),
            "no workspace created"
        );

        // Same bytes, new mtime (a sleep makes sure the clock moved on coarse filesystems).
        std::thread::sleep(std::time::Duration::from_millis(20));
        std::fs::write(a.join("x.txt"), "one").unwrap();
        let mut cache = HashCache::load(cache_path.clone());
        assert_eq!(
            source_digest(std::slice::from_ref(&a), &mut cache).unwrap(),
            d0
        );

        // A copy in another folder.
        let b = dir.path().join("b");
        std::fs::create_dir_all(b.join("sub")).unwrap();
        std::fs::copy(a.join("x.txt"), b.join("x.txt")).unwrap();
        std::fs::copy(a.join("sub/y.txt"), b.join("sub/y.txt")).unwrap();
        assert_eq!(
            source_digest(std::slice::from_ref(&b), &mut HashCache::default()).unwrap(),
            d0
        );

        // One byte changed, even with size and mtime restored, is seen once the cache entry
        // is gone; a changed size is seen through the cache.
        std::fs::write(b.join("x.txt"), "onE").unwrap();
        assert_ne!(
            source_digest(std::slice::from_ref(&b), &mut HashCache::default()).unwrap(),
            d0
        );
        std::fs::write(a.join("x.txt"), "one!").unwrap();
        let mut cache = HashCache::load(cache_path.clone());
        assert_ne!(
            source_digest(std::slice::from_ref(&a), &mut cache).unwrap(),
            d0
        );
        std::fs::write(a.join("x.txt"), "one").unwrap();
        std::fs::write(a.join("new.txt"), "").unwrap();
        assert_ne!(source_digest(&[a], &mut cache).unwrap(), d0);
    }
}
