//! Canonical JSON and fingerprints.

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

/// Digest of external source files: relative path, size and modification time of every file
/// under `paths`, sorted. Like Make and DVC's fast path, it trusts size and mtime instead of
/// hashing contents, so that a multi-gigabyte dataset is checked in milliseconds.
pub fn source_digest(paths: &[std::path::PathBuf]) -> Option<String> {
    if paths.is_empty() {
        return None;
    }
    let mut entries = Vec::new();
    for root in paths {
        walk(root, root, &mut entries);
    }
    entries.sort();
    let mut hasher = blake3::Hasher::new();
    for e in &entries {
        hasher.update(e.as_bytes());
        hasher.update(b"\n");
    }
    Some(hasher.finalize().to_hex()[..32].to_owned())
}

fn walk(root: &Path, path: &Path, out: &mut Vec<String>) {
    let Ok(meta) = std::fs::metadata(path) else {
        out.push(format!("{}\tmissing", path.display()));
        return;
    };
    if meta.is_dir() {
        let Ok(entries) = std::fs::read_dir(path) else {
            return;
        };
        for entry in entries.flatten() {
            walk(root, &entry.path(), out);
        }
    } else {
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        let rel = path.strip_prefix(root).unwrap_or(path);
        out.push(format!(
            "{}\t{}\t{}\t{mtime}",
            root.display(),
            rel.display(),
            meta.len()
        ));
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
}
