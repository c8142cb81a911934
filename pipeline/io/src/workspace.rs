//! The on-disk layout of a pipeline workspace, shared by the engine (which writes it) and the
//! SQL layer (which reads it).
//!
//! ```text
//! <workspace>/
//!   stages/<output>/MANIFEST.json        the commit point: which version is current
//!   stages/<output>/<version>/<table>/   part-*.parquet of each table of that version
//!   stages/<output>/shards/<fingerprint>/<i>-of-<n>/…   shard outputs awaiting a merge
//!   runs/part-*.parquet                  lineage: one part per `grasp run` invocation
//!   logs/<stage>/<run_id>.log            per-stage logs
//!   .grasp/lock                          held by the running `grasp run`
//!   .grasp/staging/                      versions being written (never read)
//! ```
//! A stage's output becomes visible only when its `MANIFEST.json` is atomically replaced, so a
//! stage killed at any moment leaves the previous committed version intact.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{IoError, write_atomic};

/// File name of a stage output's manifest.
pub const MANIFEST: &str = "MANIFEST.json";

/// What a committed stage output holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Stage that wrote it.
    pub stage: String,
    /// Stage kind.
    pub kind: String,
    /// Fingerprint of kind, params, inputs and engine version.
    pub fingerprint: String,
    /// Folder name of the current version under the output folder.
    pub version: String,
    /// Validated params, for `grasp status` to explain what changed.
    pub params: serde_json::Value,
    /// Input name → fingerprint it was computed from.
    pub inputs: BTreeMap<String, String>,
    /// Input name → the content digest of that input's output it read. A rerun of an input
    /// with the same fingerprint (`--force`, or changed stage code) that writes different
    /// bytes makes this stage stale; one that writes the same bytes does not.
    #[serde(default)]
    pub input_digests: BTreeMap<String, String>,
    /// BLAKE3 of the committed version's files (relative paths and bytes, in path order).
    #[serde(default)]
    pub content_digest: Option<String>,
    /// Table name → row count.
    pub tables: BTreeMap<String, u64>,
    /// Other files of the output (checkpoints, reports), relative to the version folder.
    #[serde(default)]
    pub files: Vec<String>,
    /// Commit time, microseconds since the Unix epoch.
    pub committed_at_us: i64,
    /// Version of the engine (and so of the stage code) that wrote it.
    #[serde(default)]
    pub engine_version: String,
    /// Digest of the external source files the stage read (paths, sizes, times), if any.
    #[serde(default)]
    pub source_digest: Option<String>,
}

/// A pipeline workspace folder.
#[derive(Debug, Clone)]
pub struct Workspace {
    root: PathBuf,
}

impl Workspace {
    pub fn new(root: impl Into<PathBuf>) -> Workspace {
        Workspace { root: root.into() }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Folder of one stage output.
    pub fn output_dir(&self, output: &str) -> PathBuf {
        self.root.join("stages").join(output)
    }

    pub fn manifest_path(&self, output: &str) -> PathBuf {
        self.output_dir(output).join(MANIFEST)
    }

    pub fn staging_dir(&self) -> PathBuf {
        self.root.join(".grasp").join("staging")
    }

    /// The engine's cache of source files' content hashes.
    pub fn source_hash_cache(&self) -> PathBuf {
        self.root.join(".grasp").join("source-hashes.tsv")
    }

    pub fn lock_path(&self) -> PathBuf {
        self.root.join(".grasp").join("lock")
    }

    pub fn runs_dir(&self) -> PathBuf {
        self.root.join("runs")
    }

    pub fn logs_dir(&self) -> PathBuf {
        self.root.join("logs")
    }

    /// The committed manifest of an output, if any.
    pub fn read_manifest(&self, output: &str) -> Result<Option<Manifest>, IoError> {
        let path = self.manifest_path(output);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(IoError::io("reading", &path)(e)),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| IoError::Io {
                op: "parsing manifest",
                path,
                source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
            })
    }

    /// Commits a manifest (the atomic step that publishes a version).
    pub fn write_manifest(&self, output: &str, manifest: &Manifest) -> Result<(), IoError> {
        let mut text = serde_json::to_string_pretty(manifest).expect("manifest serialises");
        text.push('\n');
        write_atomic(&self.manifest_path(output), text.as_bytes())
    }

    /// Folder of a committed table.
    pub fn table_dir(&self, output: &str, manifest: &Manifest, table: &str) -> PathBuf {
        self.output_dir(output).join(&manifest.version).join(table)
    }

    /// Every committed output, by name, sorted.
    pub fn outputs(&self) -> Result<Vec<(String, Manifest)>, IoError> {
        let dir = self.root.join("stages");
        let mut out = Vec::new();
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
            Err(e) => return Err(IoError::io("listing", &dir)(e)),
        };
        for entry in entries {
            let entry = entry.map_err(IoError::io("listing", &dir))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(m) = self.read_manifest(&name)? {
                out.push((name, m));
            }
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }

    /// Every committed table: (output, table name, folder), as the manifests list them (the
    /// core tables and the stage tables alike).
    pub fn committed_tables(&self) -> Result<Vec<(String, String, PathBuf)>, IoError> {
        let mut out = Vec::new();
        for (name, m) in self.outputs()? {
            for table in m.tables.keys() {
                out.push((
                    name.clone(),
                    table.clone(),
                    self.table_dir(&name, &m, table),
                ));
            }
        }
        Ok(out)
    }
}
