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
//!
//! The same layout lives in an object store when the workspace is a URL (`s3://bucket/prefix`,
//! `gs://…`, `az://…`): then [`Workspace::root`] is a local cache of it and the store is the
//! truth (`remote.rs` has the commit protocol there).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::remote::{Conflict, Remote, is_store_url, pause_point};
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

/// A pipeline workspace: a local folder, or an object-store prefix with a local cache.
#[derive(Debug, Clone)]
pub struct Workspace {
    root: PathBuf,
    remote: Option<Arc<Remote>>,
}

/// What [`Workspace::commit_manifest`] checks: the manifest's version when the stage started.
#[derive(Debug, Clone, Default)]
pub struct CommitToken {
    version: Option<object_store::UpdateVersion>,
}

/// The environment variable naming the folder of object-store workspaces' local caches.
pub const CACHE_ENV: &str = "GRASP_CACHE_DIR";

/// The local cache of a workspace URL: `$GRASP_CACHE_DIR`, else `$XDG_CACHE_HOME/grasp`, else
/// `~/.cache/grasp`, then `workspaces/<hash of the URL>`.
pub fn cache_dir_for(url: &str) -> PathBuf {
    let base = std::env::var_os(CACHE_ENV)
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("XDG_CACHE_HOME").map(|d| PathBuf::from(d).join("grasp")))
        .or_else(|| std::env::var_os("HOME").map(|d| PathBuf::from(d).join(".cache/grasp")))
        .unwrap_or_else(|| std::env::temp_dir().join("grasp-cache"));
    let hash = blake3::hash(url.as_bytes()).to_hex();
    base.join("workspaces").join(&hash.as_str()[..16])
}

impl Workspace {
    /// A workspace in a local folder.
    pub fn new(root: impl Into<PathBuf>) -> Workspace {
        Workspace {
            root: root.into(),
            remote: None,
        }
    }

    /// The workspace at `location`: an object-store URL (`s3://`, `gs://`, `az://`; credentials
    /// and endpoints from the store's environment variables), `file:///abs/path`, or a folder
    /// (relative to `base_dir`).
    pub fn open(location: &str, base_dir: &Path) -> Result<Workspace, IoError> {
        if is_store_url(location) {
            let remote = Remote::open(location)?;
            let cache = cache_dir_for(remote.url().as_str());
            return Ok(Workspace::with_remote(remote, cache));
        }
        if let Some(path) = location.strip_prefix("file://") {
            return Ok(Workspace::new(path));
        }
        Ok(Workspace::new(base_dir.join(location)))
    }

    /// A workspace in `remote`, cached in the local folder `cache`.
    pub fn with_remote(remote: Remote, cache: impl Into<PathBuf>) -> Workspace {
        Workspace {
            root: cache.into(),
            remote: Some(Arc::new(remote)),
        }
    }

    /// The object store, when the workspace is in one.
    pub fn remote(&self) -> Option<&Arc<Remote>> {
        self.remote.as_ref()
    }

    /// Where the workspace is, for people: its URL or its folder.
    pub fn location(&self) -> String {
        match &self.remote {
            Some(r) => r.url().to_string(),
            None => self.root.display().to_string(),
        }
    }

    /// Whether anything was ever committed or run there.
    pub fn exists(&self) -> Result<bool, IoError> {
        match &self.remote {
            Some(r) => Ok(!r.list_dirs("")?.is_empty()),
            None => Ok(self.root.is_dir()),
        }
    }

    /// The local folder: the workspace itself, or the cache of a remote one.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `path` (under the root) as a `/`-separated path relative to it.
    fn rel(&self, path: &Path) -> String {
        path.strip_prefix(&self.root)
            .unwrap_or(path)
            .components()
            .map(|c| c.as_os_str().to_string_lossy())
            .collect::<Vec<_>>()
            .join("/")
    }

    fn manifest_rel(output: &str) -> String {
        format!("stages/{output}/{MANIFEST}")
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
        Ok(self.read_manifest_versioned(output)?.0)
    }

    /// The committed manifest and the token a commit of the same output checks against.
    pub fn read_manifest_versioned(
        &self,
        output: &str,
    ) -> Result<(Option<Manifest>, CommitToken), IoError> {
        let Some(remote) = &self.remote else {
            return Ok((self.read_local_manifest(output)?, CommitToken::default()));
        };
        let rel = Self::manifest_rel(output);
        let Some((bytes, version)) = remote.get(&rel)? else {
            return Ok((None, CommitToken::default()));
        };
        let m = serde_json::from_slice(&bytes).map_err(|e| IoError::Io {
            op: "parsing manifest",
            path: PathBuf::from(remote.url_of(&rel)),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        })?;
        Ok((
            Some(m),
            CommitToken {
                version: Some(version),
            },
        ))
    }

    fn read_local_manifest(&self, output: &str) -> Result<Option<Manifest>, IoError> {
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

    /// Commits a manifest (the atomic step that publishes a version), whatever was there.
    pub fn write_manifest(&self, output: &str, manifest: &Manifest) -> Result<(), IoError> {
        self.commit_manifest(output, manifest, None)
    }

    /// Commits a manifest. In a store, with `token` (from [`Self::read_manifest_versioned`]
    /// before the stage ran), only if the manifest is still the one read then: `Create` if
    /// there was none, `Update` on its version otherwise ([`IoError::Conflict`] if it changed).
    pub fn commit_manifest(
        &self,
        output: &str,
        manifest: &Manifest,
        token: Option<&CommitToken>,
    ) -> Result<(), IoError> {
        let mut text = serde_json::to_string_pretty(manifest).expect("manifest serialises");
        text.push('\n');
        let Some(remote) = &self.remote else {
            return write_atomic(&self.manifest_path(output), text.as_bytes());
        };
        pause_point("manifest-put");
        let rel = Self::manifest_rel(output);
        let mode = match token {
            None => object_store::PutMode::Overwrite,
            Some(CommitToken { version: None }) => object_store::PutMode::Create,
            Some(CommitToken { version: Some(v) }) => object_store::PutMode::Update(v.clone()),
        };
        match remote.put(&rel, text.into_bytes(), mode)? {
            Ok(_) => Ok(()),
            Err(Conflict) => Err(IoError::Conflict {
                url: remote.url_of(&rel),
            }),
        }
    }

    /// The local folder of a committed version (`stages/<output>/<version>`), downloaded into
    /// the cache first when the workspace is in a store.
    pub fn version_dir(&self, output: &str, manifest: &Manifest) -> Result<PathBuf, IoError> {
        let dir = self.output_dir(output).join(&manifest.version);
        if let Some(remote) = &self.remote {
            remote.download_dir(&self.rel(&dir), None, &dir)?;
        }
        Ok(dir)
    }

    /// Uploads a local folder under the root to the same place in the store (nothing to do
    /// for a local workspace).
    pub fn publish_dir(&self, dir: &Path) -> Result<(), IoError> {
        if let Some(remote) = &self.remote {
            remote.upload_dir(dir, &self.rel(dir))?;
        }
        Ok(())
    }

    /// Uploads one local file under the root to the same place in the store.
    pub fn publish_file(&self, file: &Path) -> Result<(), IoError> {
        let Some(remote) = &self.remote else {
            return Ok(());
        };
        let bytes = std::fs::read(file).map_err(IoError::io("reading", file))?;
        remote
            .put(&self.rel(file), bytes, object_store::PutMode::Overwrite)?
            .map_err(|Conflict| IoError::Conflict {
                url: remote.url_of(&self.rel(file)),
            })?;
        Ok(())
    }

    /// Removes a folder under the root: the local copy (whatever is left of it: a missing or
    /// half-removed folder is not an error), then the store's (whose error is returned).
    pub fn remove_dir(&self, dir: &Path) -> Result<(), IoError> {
        let _ = std::fs::remove_dir_all(dir);
        self.unpublish_dir(dir)
    }

    /// Deletes a folder under the root from the store (nothing to do for a local workspace).
    pub fn unpublish_dir(&self, dir: &Path) -> Result<(), IoError> {
        match &self.remote {
            Some(remote) => remote.delete_prefix(&self.rel(dir)),
            None => Ok(()),
        }
    }

    /// The version folders an output holds in the store (committed or not).
    pub fn stored_versions(&self, output: &str) -> Result<Vec<String>, IoError> {
        match &self.remote {
            Some(remote) => Ok(remote
                .list_dirs(&format!("stages/{output}"))?
                .into_iter()
                .filter(|d| d.starts_with("v-"))
                .collect()),
            None => Ok(Vec::new()),
        }
    }

    /// Publishes a finished shard folder (`stages/<o>/shards/<fp>/<i>-of-<n>`) and its marker.
    pub fn publish_shard(&self, shard_dir: &Path, run_id: &str) -> Result<(), IoError> {
        match &self.remote {
            Some(remote) => remote.publish_shard(&self.rel(shard_dir), run_id, shard_dir),
            None => Ok(()),
        }
    }

    /// Replaces the local shard folders under `shards_root` by the complete shards in the
    /// store (nothing to do for a local workspace, where they are the truth).
    pub fn fetch_shards(&self, shards_root: &Path) -> Result<(), IoError> {
        let Some(remote) = &self.remote else {
            return Ok(());
        };
        if shards_root.exists() {
            std::fs::remove_dir_all(shards_root).map_err(IoError::io("removing", shards_root))?;
        }
        remote.fetch_shards(&self.rel(shards_root), shards_root)?;
        Ok(())
    }

    /// Folder of a committed table.
    pub fn table_dir(&self, output: &str, manifest: &Manifest, table: &str) -> PathBuf {
        self.output_dir(output).join(&manifest.version).join(table)
    }

    /// Every committed output, by name, sorted.
    pub fn outputs(&self) -> Result<Vec<(String, Manifest)>, IoError> {
        let mut out = Vec::new();
        if let Some(remote) = &self.remote {
            for name in remote.list_dirs("stages")? {
                if let Some(m) = self.read_manifest(&name)? {
                    out.push((name, m));
                }
            }
            return Ok(out);
        }
        let dir = self.root.join("stages");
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

    /// Every committed table: (output, table name, local folder), as the manifests list them
    /// (the core tables and the stage tables alike); a store's are downloaded into the cache.
    pub fn committed_tables(&self) -> Result<Vec<(String, String, PathBuf)>, IoError> {
        let mut out = Vec::new();
        for (name, m) in self.outputs()? {
            let version = self.version_dir(&name, &m)?;
            for table in m.tables.keys() {
                out.push((name.clone(), table.clone(), version.join(table)));
            }
        }
        Ok(out)
    }

    /// Every committed table where it lives: (output, table name, folder or URL ending in
    /// `/`), for engines that read the store directly (DataFusion).
    pub fn committed_table_locations(&self) -> Result<Vec<(String, String, String)>, IoError> {
        let mut out = Vec::new();
        for (name, m) in self.outputs()? {
            for table in m.tables.keys() {
                let dir = self.table_dir(&name, &m, table);
                let location = match &self.remote {
                    Some(remote) => format!("{}/", remote.url_of(&self.rel(&dir))),
                    None => dir.display().to_string(),
                };
                out.push((name.clone(), table.clone(), location));
            }
        }
        Ok(out)
    }

    /// Where the lineage table `runs` lives, if any run was recorded.
    pub fn runs_location(&self) -> Result<Option<String>, IoError> {
        match &self.remote {
            Some(remote) => Ok((!remote.list("runs")?.is_empty()).then(|| remote.url_of("runs/"))),
            None => Ok(self
                .runs_dir()
                .is_dir()
                .then(|| self.runs_dir().display().to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_location_is_a_folder_a_file_url_or_a_store() {
        let base = Path::new("/pipelines");
        let ws = Workspace::open("runs/q", base).unwrap();
        assert!(ws.remote().is_none());
        assert_eq!(ws.root(), Path::new("/pipelines/runs/q"));
        let ws = Workspace::open("file:///data/ws", base).unwrap();
        assert!(ws.remote().is_none());
        assert_eq!(ws.root(), Path::new("/data/ws"));
        let ws = Workspace::open("s3://bucket/some/prefix", base).unwrap();
        assert_eq!(ws.location(), "s3://bucket/some/prefix/");
        let remote = ws.remote().unwrap();
        assert_eq!(remote.store_url().as_str(), "s3://bucket/");
        assert_eq!(
            remote.url_of("stages/sim/MANIFEST.json"),
            "s3://bucket/some/prefix/stages/sim/MANIFEST.json"
        );
        // The cache is per URL, under the cache folder.
        assert!(
            ws.root()
                .ends_with(&blake3::hash(b"s3://bucket/some/prefix/").to_hex()[..16])
        );
        let e = Workspace::open("ftp://host/x", base);
        assert!(
            e.is_ok_and(|w| w.remote().is_none()),
            "not a store scheme: a folder name"
        );
    }

    #[test]
    fn a_manifest_commit_in_a_store_checks_the_version_read_before() {
        let dir = tempfile::tempdir().unwrap();
        let url = url::Url::parse("memory://b/ws/").unwrap();
        let ws = Workspace::with_remote(
            Remote::with_store(url, Arc::new(object_store::memory::InMemory::new())),
            dir.path(),
        );
        let m = |version: &str| Manifest {
            stage: "sim".into(),
            kind: "simulate".into(),
            fingerprint: "f".into(),
            version: version.into(),
            params: serde_json::Value::Null,
            inputs: BTreeMap::new(),
            input_digests: BTreeMap::new(),
            content_digest: None,
            tables: BTreeMap::new(),
            files: Vec::new(),
            committed_at_us: 0,
            engine_version: String::new(),
            source_digest: None,
        };
        let (none, empty) = ws.read_manifest_versioned("sim").unwrap();
        assert!(none.is_none());
        ws.commit_manifest("sim", &m("v-1"), Some(&empty)).unwrap();
        // A second writer that also saw no manifest loses.
        let e = ws
            .commit_manifest("sim", &m("v-2"), Some(&empty))
            .unwrap_err();
        assert!(matches!(e, IoError::Conflict { .. }), "{e}");
        let (now, token) = ws.read_manifest_versioned("sim").unwrap();
        assert_eq!(now.unwrap().version, "v-1");
        ws.commit_manifest("sim", &m("v-3"), Some(&token)).unwrap();
        // The token of v-1 is stale now.
        let e = ws
            .commit_manifest("sim", &m("v-4"), Some(&token))
            .unwrap_err();
        assert!(matches!(e, IoError::Conflict { .. }), "{e}");
        assert_eq!(ws.read_manifest("sim").unwrap().unwrap().version, "v-3");
        assert_eq!(ws.outputs().unwrap().len(), 1);
    }
}
