//! Workspaces on object storage (`s3://`, `gs://`, `az://`), through the `object_store` crate,
//! the one DataFusion reads with.
//!
//! The store holds the workspace, in the same layout as a local one (`workspace.rs`). A local
//! folder, the cache, mirrors what this process needs of it: a stage runs into a local staging
//! folder as on a local workspace and reads its inputs from local copies of committed versions.
//! A version is immutable once committed (its folder name is new for every run), so a complete
//! local copy never goes stale; copies are downloaded into a hidden folder and renamed into
//! place, so a copy that exists is complete.
//!
//! **Committing without rename.** A store has no rename, so a stage version is committed as
//! Delta Lake and Iceberg commit: every file of the version is uploaded under its fresh prefix
//! (`stages/<output>/v-<run>/…`), then the manifest is written with a conditional put: `Create`
//! when there was none, `Update` on the version (`ETag`) read before the stage ran otherwise. A
//! reader reads the manifest first and only the files of the version it names, so it never sees
//! a half-written version; a writer killed before the manifest put leaves an unreferenced
//! prefix, which the next exclusive run deletes.
//!
//! **The lock** is an object, `.grasp/lock`, created with `Create` and holding its owner (host,
//! process, run) and a lease, renewed by a thread with `Update` on its own last version. An
//! expired lease, or a holder on this host whose process is gone, is taken over with `Update`
//! on the stale version, so two takers cannot both win. Shard processes hold leases
//! `.grasp/shards/<owner>.json` instead (shared): an exclusive run refuses while a live lease
//! exists, a shard refuses while a live exclusive lock exists; each writes its own object first
//! and checks the other's second, so of two that race at least one sees the other.
//!
//! **Shards** upload their output to `stages/<output>/shards/<fingerprint>/<i>-of-<n>/<run>/…`
//! and then write the marker `…/<i>-of-<n>.json` naming that run and its files: a shard counts
//! as complete only by its marker, and a rerun of a shard replaces the marker, never mixing
//! files of two attempts.

use std::collections::BTreeSet;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use futures::{StreamExt, TryStreamExt};
use object_store::path::Path as ObjPath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload, UpdateVersion};
use serde::{Deserialize, Serialize};

use crate::IoError;

/// Uploads and downloads in flight at once.
const CONCURRENCY: usize = 8;

/// The environment variable naming a point at which the process stops (prints
/// `grasp: paused at <point>` to stderr and sleeps), for the kill tests: `part-upload` (after
/// the first file of a version is uploaded) or `manifest-put` (every file uploaded, the
/// manifest not yet written).
pub const PAUSE_ENV: &str = "GRASP_TEST_PAUSE_AT";

/// Seconds a lock or shard lease lasts without renewal (default 120; renewed every third).
pub const LEASE_ENV: &str = "GRASP_LOCK_LEASE_S";

/// Stops here when [`PAUSE_ENV`] names `point` (the kill tests' hook; never set otherwise).
pub fn pause_point(point: &str) {
    if std::env::var(PAUSE_ENV).is_ok_and(|p| p == point) {
        eprintln!("grasp: paused at {point}");
        loop {
            std::thread::sleep(Duration::from_hours(1));
        }
    }
}

/// The runtime every store call runs on: one for the process, so that callers that are inside
/// a runtime already (`grasp sql`) and callers that are not (the engine's stage threads) block
/// the same way.
fn runtime() -> &'static tokio::runtime::Runtime {
    static RT: OnceLock<tokio::runtime::Runtime> = OnceLock::new();
    RT.get_or_init(|| {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("grasp-store")
            .enable_all()
            .build()
            .expect("a tokio runtime starts")
    })
}

/// Runs `f` on the store runtime and waits for it (from any thread, inside a runtime or not).
fn block_on<F>(f: F) -> F::Output
where
    F: Future + Send + 'static,
    F::Output: Send + 'static,
{
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    runtime().spawn(async move {
        let _ = tx.send(f.await);
    });
    rx.recv().expect("the store task reports")
}

/// Whether `location` names an object store (`scheme://…`) rather than a local folder.
pub fn is_store_url(location: &str) -> bool {
    location.split_once("://").is_some_and(|(scheme, _)| {
        matches!(
            scheme,
            "s3" | "s3a" | "gs" | "az" | "abfs" | "abfss" | "memory"
        )
    })
}

/// A workspace's object store: the store, the workspace's prefix in it, and its URL.
#[derive(Debug)]
pub struct Remote {
    url: url::Url,
    store: Arc<dyn ObjectStore>,
    prefix: ObjPath,
    owner: Owner,
}

/// Who holds a lock: this host and process.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct Owner {
    host: String,
    pid: u32,
}

impl Owner {
    fn this_process() -> Owner {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .ok()
            .or_else(|| std::env::var("HOSTNAME").ok())
            .unwrap_or_else(|| "unknown-host".into());
        Owner {
            host: host.trim().to_owned(),
            pid: std::process::id(),
        }
    }

    /// The holder's process is on this host and has exited (Linux: no `/proc/<pid>`).
    fn gone(&self) -> bool {
        let me = Owner::this_process();
        self.host == me.host
            && self.pid != me.pid
            && Path::new("/proc/self").exists()
            && !Path::new(&format!("/proc/{}", self.pid)).exists()
    }
}

/// The lock object's content.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LockRecord {
    #[serde(flatten)]
    owner: Owner,
    run_id: String,
    /// Microseconds since the Unix epoch.
    lease_until_us: i64,
}

impl LockRecord {
    fn stale(&self) -> bool {
        self.lease_until_us < now_us() || self.owner.gone()
    }

    fn holder(&self) -> String {
        format!(
            "{} pid {}, run {}",
            self.owner.host, self.owner.pid, self.run_id
        )
    }
}

/// A shard's completion marker.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ShardMarker {
    run_id: String,
    /// Paths relative to the shard's run prefix.
    files: Vec<String>,
}

fn now_us() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

fn lease() -> Duration {
    let secs = std::env::var(LEASE_ENV)
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|s| *s > 0.0)
        .unwrap_or(120.0);
    Duration::from_secs_f64(secs)
}

/// The outcome of a conditional put that lost: another writer got there first.
#[derive(Debug)]
pub struct Conflict;

impl Remote {
    /// Opens the store of `url` with credentials and endpoints from the store's standard
    /// environment variables (`AWS_*`, `GOOGLE_*`, `AZURE_*`; e.g. `AWS_ENDPOINT` and
    /// `AWS_ALLOW_HTTP=true` for a local S3 server).
    pub fn open(url: &str) -> Result<Remote, IoError> {
        let mut parsed = url::Url::parse(url).map_err(|e| IoError::BadUrl {
            url: url.to_owned(),
            reason: e.to_string(),
        })?;
        if !parsed.path().ends_with('/') {
            let p = format!("{}/", parsed.path());
            parsed.set_path(&p);
        }
        let bucket_url = format!("{}://{}", parsed.scheme(), parsed.host_str().unwrap_or(""));
        let store: Arc<dyn ObjectStore> = match parsed.scheme() {
            "s3" | "s3a" => Arc::new(
                object_store::aws::AmazonS3Builder::from_env()
                    .with_url(&bucket_url)
                    .build()
                    .map_err(store_err("opening", url))?,
            ),
            "gs" => Arc::new(
                object_store::gcp::GoogleCloudStorageBuilder::from_env()
                    .with_url(&bucket_url)
                    .build()
                    .map_err(store_err("opening", url))?,
            ),
            "az" | "abfs" | "abfss" => Arc::new(
                object_store::azure::MicrosoftAzureBuilder::from_env()
                    .with_url(&bucket_url)
                    .build()
                    .map_err(store_err("opening", url))?,
            ),
            "memory" => Arc::new(object_store::memory::InMemory::new()),
            other => {
                return Err(IoError::BadUrl {
                    url: url.to_owned(),
                    reason: format!(
                        "unknown scheme `{other}` (object stores: s3://, gs://, az://; a local folder is a plain path)"
                    ),
                });
            }
        };
        Ok(Remote::with_store(parsed, store))
    }

    /// A workspace at `url` (its path is the prefix) in `store`.
    pub fn with_store(url: url::Url, store: Arc<dyn ObjectStore>) -> Remote {
        let prefix = ObjPath::from(url.path().trim_matches('/'));
        Remote {
            url,
            store,
            prefix,
            owner: Owner::this_process(),
        }
    }

    /// The workspace's URL, ending in `/`.
    pub fn url(&self) -> &url::Url {
        &self.url
    }

    /// `scheme://bucket`, the URL DataFusion registers the store under.
    pub fn store_url(&self) -> url::Url {
        let mut u = self.url.clone();
        u.set_path("/");
        u
    }

    pub fn store(&self) -> Arc<dyn ObjectStore> {
        Arc::clone(&self.store)
    }

    /// The URL of `rel` (a `/`-separated path inside the workspace).
    pub fn url_of(&self, rel: &str) -> String {
        format!("{}{}", self.url, rel.trim_start_matches('/'))
    }

    fn path(&self, rel: &str) -> ObjPath {
        let mut p = self.prefix.clone();
        for part in rel.split('/').filter(|s| !s.is_empty()) {
            p = p.clone().join(part);
        }
        p
    }

    /// `rel` of an object path under the prefix.
    fn rel_of(&self, p: &ObjPath) -> String {
        let full = p.as_ref();
        let pre = self.prefix.as_ref();
        full.strip_prefix(pre)
            .unwrap_or(full)
            .trim_start_matches('/')
            .to_owned()
    }

    /// The object `rel` and its version, or `None` if it does not exist.
    pub fn get(&self, rel: &str) -> Result<Option<(bytes::Bytes, UpdateVersion)>, IoError> {
        let (store, path, url) = (self.store(), self.path(rel), self.url_of(rel));
        block_on(async move {
            match store.get(&path).await {
                Ok(r) => {
                    let version = UpdateVersion {
                        e_tag: r.meta.e_tag.clone(),
                        version: r.meta.version.clone(),
                    };
                    let bytes = r.bytes().await.map_err(store_err("reading", &url))?;
                    Ok(Some((bytes, version)))
                }
                Err(object_store::Error::NotFound { .. }) => Ok(None),
                Err(e) => Err(store_err("reading", &url)(e)),
            }
        })
    }

    /// Writes `rel` in `mode`; `Err(Conflict)` inside `Ok` when a `Create` or `Update` lost.
    pub fn put(
        &self,
        rel: &str,
        bytes: Vec<u8>,
        mode: PutMode,
    ) -> Result<Result<UpdateVersion, Conflict>, IoError> {
        let (store, path, url) = (self.store(), self.path(rel), self.url_of(rel));
        block_on(async move {
            let opts = PutOptions {
                mode,
                ..PutOptions::default()
            };
            match store.put_opts(&path, PutPayload::from(bytes), opts).await {
                Ok(r) => Ok(Ok(UpdateVersion::from(r))),
                Err(
                    object_store::Error::AlreadyExists { .. }
                    | object_store::Error::Precondition { .. },
                ) => Ok(Err(Conflict)),
                Err(e) => Err(store_err("writing", &url)(e)),
            }
        })
    }

    /// Deletes `rel` (absent is fine).
    pub fn delete(&self, rel: &str) -> Result<(), IoError> {
        let (store, path, url) = (self.store(), self.path(rel), self.url_of(rel));
        block_on(async move {
            match store.delete(&path).await {
                Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
                Err(e) => Err(store_err("deleting", &url)(e)),
            }
        })
    }

    /// Every object under `rel/`, as paths relative to the workspace, sorted.
    pub fn list(&self, rel: &str) -> Result<Vec<String>, IoError> {
        let (store, path, url) = (self.store(), self.path(rel), self.url_of(rel));
        let metas: Vec<object_store::ObjectMeta> = block_on(async move {
            store
                .list(Some(&path))
                .try_collect()
                .await
                .map_err(store_err("listing", &url))
        })?;
        let mut out: Vec<String> = metas.iter().map(|m| self.rel_of(&m.location)).collect();
        out.sort();
        Ok(out)
    }

    /// The names of the folders directly under `rel/`, sorted.
    pub fn list_dirs(&self, rel: &str) -> Result<Vec<String>, IoError> {
        Ok(self.list_level(rel)?.0)
    }

    /// The folders directly under `rel/` (names) and the objects directly there (paths
    /// relative to the workspace), each sorted: one delimited listing, nothing deeper.
    fn list_level(&self, rel: &str) -> Result<(Vec<String>, Vec<String>), IoError> {
        let (store, path, url) = (self.store(), self.path(rel), self.url_of(rel));
        let listed = block_on(async move {
            store
                .list_with_delimiter(Some(&path))
                .await
                .map_err(store_err("listing", &url))
        })?;
        let mut dirs: Vec<String> = listed
            .common_prefixes
            .iter()
            .filter_map(|p| p.filename().map(str::to_owned))
            .collect();
        let mut files: Vec<String> = listed
            .objects
            .iter()
            .map(|m| self.rel_of(&m.location))
            .collect();
        dirs.sort();
        files.sort();
        Ok((dirs, files))
    }

    /// Deletes every object under `rel/`.
    pub fn delete_prefix(&self, rel: &str) -> Result<(), IoError> {
        let (store, path, url) = (self.store(), self.path(rel), self.url_of(rel));
        block_on(async move {
            let locations = store.list(Some(&path)).map_ok(|m| m.location).boxed();
            store
                .delete_stream(locations)
                .try_collect::<Vec<_>>()
                .await
                .map(|_| ())
                .map_err(store_err("deleting", &url))
        })
    }

    /// Uploads every file under the local folder `dir` to `rel/<its relative path>`, at most
    /// [`CONCURRENCY`] at once; returns the relative paths, sorted. Hidden files are skipped.
    pub fn upload_dir(&self, dir: &Path, rel: &str) -> Result<Vec<String>, IoError> {
        let mut files = Vec::new();
        walk(dir, dir, &mut files)?;
        files.sort();
        let jobs: Vec<(PathBuf, ObjPath, String)> = files
            .iter()
            .map(|f| {
                let target = format!("{}/{f}", rel.trim_end_matches('/'));
                (dir.join(f), self.path(&target), self.url_of(&target))
            })
            .collect();
        let store = self.store();
        block_on(async move {
            let uploaded = std::sync::atomic::AtomicUsize::new(0);
            let uploaded = &uploaded;
            futures::stream::iter(jobs.into_iter().map(|(local, path, url)| {
                let store = Arc::clone(&store);
                async move {
                    upload_file(&store, &local, &path, &url).await?;
                    if uploaded.fetch_add(1, Ordering::SeqCst) == 0 {
                        pause_point("part-upload");
                    }
                    Ok::<(), IoError>(())
                }
            }))
            .buffer_unordered(CONCURRENCY)
            .try_collect::<Vec<()>>()
            .await
        })?;
        Ok(files)
    }

    /// Downloads `rel/<f>` for every `f` of `files` (or every object under `rel/` when `None`)
    /// into the local folder `dest`, through a hidden sibling folder renamed into place, so
    /// that `dest`, once it exists, is complete. Does nothing when `dest` exists.
    pub fn download_dir(
        &self,
        rel: &str,
        files: Option<&[String]>,
        dest: &Path,
    ) -> Result<(), IoError> {
        if dest.is_dir() {
            return Ok(());
        }
        let rel = rel.trim_end_matches('/');
        let files: Vec<String> = match files {
            Some(f) => f.to_vec(),
            None => self
                .list(rel)?
                .into_iter()
                .filter_map(|p| p.strip_prefix(&format!("{rel}/")).map(str::to_owned))
                .collect(),
        };
        let parent = dest.parent().expect("a cache folder has a parent");
        std::fs::create_dir_all(parent).map_err(IoError::io("creating folder", parent))?;
        let tmp = parent.join(format!(
            ".{}-download-{}",
            dest.file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default(),
            std::process::id()
        ));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(IoError::io("removing", &tmp))?;
        }
        let jobs: Vec<(ObjPath, String, PathBuf)> = files
            .iter()
            .map(|f| {
                let r = format!("{rel}/{f}");
                (self.path(&r), self.url_of(&r), tmp.join(f))
            })
            .collect();
        let store = self.store();
        block_on(async move {
            futures::stream::iter(jobs.into_iter().map(|(path, url, local)| {
                let store = Arc::clone(&store);
                async move {
                    let bytes = store
                        .get(&path)
                        .await
                        .map_err(store_err("reading", &url))?
                        .bytes()
                        .await
                        .map_err(store_err("reading", &url))?;
                    if let Some(p) = local.parent() {
                        tokio::fs::create_dir_all(p)
                            .await
                            .map_err(IoError::io("creating folder", p))?;
                    }
                    tokio::fs::write(&local, &bytes)
                        .await
                        .map_err(IoError::io("writing", &local))
                }
            }))
            .buffer_unordered(CONCURRENCY)
            .try_collect::<Vec<()>>()
            .await
        })?;
        std::fs::create_dir_all(&tmp).map_err(IoError::io("creating folder", &tmp))?;
        match std::fs::rename(&tmp, dest) {
            Ok(()) => Ok(()),
            // Another process of this cache finished the same copy first: theirs is complete.
            Err(_) if dest.is_dir() => {
                let _ = std::fs::remove_dir_all(&tmp);
                Ok(())
            }
            Err(e) => Err(IoError::io("renaming into place", dest)(e)),
        }
    }

    /// Takes the workspace lock: exclusive for a plain run, a shard lease for a shard run.
    pub fn lock(self: &Arc<Self>, run_id: &str, shared: bool) -> Result<RemoteLock, IoError> {
        let record = || LockRecord {
            owner: self.owner.clone(),
            run_id: run_id.to_owned(),
            lease_until_us: now_us() + lease().as_micros() as i64,
        };
        let json = |r: &LockRecord| serde_json::to_vec_pretty(r).expect("lock record serialises");
        if shared {
            let rel = format!(
                ".grasp/shards/{}-{}-{run_id}.json",
                self.owner.host, self.owner.pid
            );
            let version = self
                .put(&rel, json(&record()), PutMode::Overwrite)?
                .map_err(|Conflict| self.locked("a conflicting shard lease"))?;
            if let Some((bytes, _)) = self.get(EXCLUSIVE)?
                && let Ok(held) = serde_json::from_slice::<LockRecord>(&bytes)
                && !held.stale()
            {
                self.delete(&rel)?;
                return Err(self.locked(&held.holder()));
            }
            return Ok(RemoteLock::start(self, rel, version, run_id, true));
        }
        // Exclusive: create, or take over a stale lock by its version.
        let mut version = None;
        for _ in 0..5 {
            if let Ok(v) = self.put(EXCLUSIVE, json(&record()), PutMode::Create)? {
                version = Some(v);
                break;
            }
            let Some((bytes, current)) = self.get(EXCLUSIVE)? else {
                continue; // released in between: create again
            };
            match serde_json::from_slice::<LockRecord>(&bytes) {
                Ok(held) if !held.stale() => return Err(self.locked(&held.holder())),
                _ => {
                    tracing::warn!(
                        "taking over the stale lock of {}: {}",
                        self.url,
                        String::from_utf8_lossy(&bytes)
                    );
                    if let Ok(v) = self.put(EXCLUSIVE, json(&record()), PutMode::Update(current))? {
                        version = Some(v);
                        break;
                    }
                }
            }
        }
        let version =
            version.ok_or_else(|| self.locked("another run taking it at the same moment"))?;
        let lock = RemoteLock::start(self, EXCLUSIVE.to_owned(), version, run_id, false);
        // Live shard leases keep it shared.
        for lease_rel in self.list(".grasp/shards")? {
            if let Some((bytes, _)) = self.get(&lease_rel)? {
                match serde_json::from_slice::<LockRecord>(&bytes) {
                    Ok(held) if !held.stale() => {
                        drop(lock);
                        return Err(self.locked(&format!("shard {}", held.holder())));
                    }
                    _ => self.delete(&lease_rel)?,
                }
            }
        }
        Ok(lock)
    }

    fn locked(&self, holder: &str) -> IoError {
        IoError::Locked {
            workspace: self.url.to_string(),
            holder: holder.to_owned(),
        }
    }

    /// Uploads a finished shard folder and then its marker.
    pub fn publish_shard(
        &self,
        shard_rel: &str,
        run_id: &str,
        local: &Path,
    ) -> Result<(), IoError> {
        let files = self.upload_dir(local, &format!("{shard_rel}/{run_id}"))?;
        let marker = ShardMarker {
            run_id: run_id.to_owned(),
            files,
        };
        self.put(
            &format!("{shard_rel}.json"),
            serde_json::to_vec_pretty(&marker).expect("marker serialises"),
            PutMode::Overwrite,
        )?
        .map_err(|Conflict| self.locked("a shard marker"))?;
        Ok(())
    }

    /// Downloads every complete shard under `root_rel` (`stages/<o>/shards/<fp>`) into the
    /// local folder `dest/<i>-of-<n>/`; returns the shard folder names found.
    pub fn fetch_shards(&self, root_rel: &str, dest: &Path) -> Result<BTreeSet<String>, IoError> {
        let mut names = BTreeSet::new();
        // The markers sit beside the shard folders: one level, not every shard's files.
        for obj in self.list_level(root_rel)?.1 {
            let Some(name) = obj
                .strip_prefix(&format!("{root_rel}/"))
                .and_then(|n| n.strip_suffix(".json"))
            else {
                continue;
            };
            let Some((bytes, _)) = self.get(&obj)? else {
                continue;
            };
            let marker: ShardMarker = serde_json::from_slice(&bytes).map_err(|e| IoError::Io {
                op: "parsing shard marker",
                path: PathBuf::from(self.url_of(&obj)),
                source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
            })?;
            let local = dest.join(name);
            if local.exists() {
                std::fs::remove_dir_all(&local).map_err(IoError::io("removing", &local))?;
            }
            self.download_dir(
                &format!("{root_rel}/{name}/{}", marker.run_id),
                Some(&marker.files),
                &local,
            )?;
            names.insert(name.to_owned());
        }
        Ok(names)
    }
}

impl Remote {
    /// Removes shard uploads nobody will merge: folders of other fingerprints than `keep`
    /// under `shards_rel` (`stages/<o>/shards`), and attempts no marker names. Only for a
    /// holder of the exclusive lock (no shard run is live then).
    pub fn prune_shards(&self, shards_rel: &str, keep: &str) -> Result<(), IoError> {
        for fp in self.list_dirs(shards_rel)? {
            let fp_rel = format!("{shards_rel}/{fp}");
            if fp != keep {
                self.delete_prefix(&fp_rel)?;
                continue;
            }
            for shard in self.list_dirs(&fp_rel)? {
                let named = match self.get(&format!("{fp_rel}/{shard}.json"))? {
                    Some((bytes, _)) => serde_json::from_slice::<ShardMarker>(&bytes)
                        .ok()
                        .map(|m| m.run_id),
                    None => None,
                };
                for attempt in self.list_dirs(&format!("{fp_rel}/{shard}"))? {
                    if named.as_deref() != Some(attempt.as_str()) {
                        self.delete_prefix(&format!("{fp_rel}/{shard}/{attempt}"))?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// The exclusive lock's object.
const EXCLUSIVE: &str = ".grasp/lock";

/// A held lock or shard lease, renewed by a thread until dropped; dropping deletes it.
pub struct RemoteLock {
    remote: Arc<Remote>,
    rel: String,
    stop: Arc<AtomicBool>,
    renewer: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for RemoteLock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RemoteLock({})", self.remote.url_of(&self.rel))
    }
}

impl RemoteLock {
    fn start(
        remote: &Arc<Remote>,
        rel: String,
        version: UpdateVersion,
        run_id: &str,
        shared: bool,
    ) -> RemoteLock {
        let stop = Arc::new(AtomicBool::new(false));
        let renewer = {
            let (remote, rel, stop, run_id) = (
                Arc::clone(remote),
                rel.clone(),
                Arc::clone(&stop),
                run_id.to_owned(),
            );
            std::thread::Builder::new()
                .name("grasp-lease".into())
                .spawn(move || {
                    let mut version = version;
                    let step = lease() / 3;
                    let tick = Duration::from_millis(100).min(step);
                    let mut waited = Duration::ZERO;
                    while !stop.load(Ordering::SeqCst) {
                        std::thread::sleep(tick);
                        waited += tick;
                        if waited < step {
                            continue;
                        }
                        waited = Duration::ZERO;
                        let record = LockRecord {
                            owner: remote.owner.clone(),
                            run_id: run_id.clone(),
                            lease_until_us: now_us() + lease().as_micros() as i64,
                        };
                        let bytes = serde_json::to_vec_pretty(&record).expect("serialises");
                        let mode = if shared {
                            PutMode::Overwrite
                        } else {
                            PutMode::Update(version.clone())
                        };
                        match remote.put(&rel, bytes, mode) {
                            Ok(Ok(v)) => version = v,
                            Ok(Err(Conflict)) => {
                                tracing::error!(
                                    "lost the lock of {}: another run took it over",
                                    remote.url
                                );
                                return;
                            }
                            Err(e) => tracing::warn!(
                                "renewing the lock of {}: {}",
                                remote.url,
                                grasp_schema::error::chain(&e)
                            ),
                        }
                    }
                })
                .expect("a thread starts")
        };
        RemoteLock {
            remote: Arc::clone(remote),
            rel,
            stop,
            renewer: Some(renewer),
        }
    }
}

impl Drop for RemoteLock {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.renewer.take() {
            let _ = h.join();
        }
        if let Err(e) = self.remote.delete(&self.rel) {
            tracing::warn!("releasing the lock: {}", grasp_schema::error::chain(&e));
        }
    }
}

async fn upload_file(
    store: &Arc<dyn ObjectStore>,
    local: &Path,
    path: &ObjPath,
    url: &str,
) -> Result<(), IoError> {
    use tokio::io::AsyncWriteExt;
    // Small files in one put; big ones (checkpoints, image parts) as multipart uploads, which
    // the store assembles only when complete.
    const SINGLE_PUT: u64 = 16 << 20;
    let size = tokio::fs::metadata(local)
        .await
        .map_err(IoError::io("reading", local))?
        .len();
    if size <= SINGLE_PUT {
        let bytes = tokio::fs::read(local)
            .await
            .map_err(IoError::io("reading", local))?;
        store
            .put(path, PutPayload::from(bytes))
            .await
            .map_err(store_err("writing", url))?;
        return Ok(());
    }
    let mut file = tokio::fs::File::open(local)
        .await
        .map_err(IoError::io("reading", local))?;
    let mut writer = object_store::buffered::BufWriter::with_capacity(
        Arc::clone(store),
        path.clone(),
        SINGLE_PUT as usize,
    );
    tokio::io::copy(&mut file, &mut writer)
        .await
        .map_err(IoError::io("uploading", local))?;
    writer
        .shutdown()
        .await
        .map_err(IoError::io("uploading", local))?;
    Ok(())
}

fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<(), IoError> {
    for entry in std::fs::read_dir(dir).map_err(IoError::io("listing", dir))? {
        let entry = entry.map_err(IoError::io("listing", dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        let p = entry.path();
        if p.is_dir() {
            walk(root, &p, out)?;
        } else {
            let rel = p.strip_prefix(root).expect("under root");
            out.push(
                rel.components()
                    .map(|c| c.as_os_str().to_string_lossy())
                    .collect::<Vec<_>>()
                    .join("/"),
            );
        }
    }
    Ok(())
}

fn store_err(op: &'static str, url: &str) -> impl FnOnce(object_store::Error) -> IoError {
    let url = url.to_owned();
    move |source| IoError::Store {
        op,
        url,
        source: grasp_schema::error::Foreign(Box::new(source)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn remote() -> Arc<Remote> {
        let url = url::Url::parse("memory://bucket/ws/").unwrap();
        Arc::new(Remote::with_store(
            url,
            Arc::new(object_store::memory::InMemory::new()),
        ))
    }

    fn record(pid: u32, lease_until_us: i64) -> Vec<u8> {
        serde_json::to_vec(&LockRecord {
            owner: Owner {
                host: Owner::this_process().host,
                pid,
            },
            run_id: "r".into(),
            lease_until_us,
        })
        .unwrap()
    }

    #[test]
    fn conditional_puts_refuse_a_changed_object() {
        let r = remote();
        let v1 = r
            .put("m.json", b"1".to_vec(), PutMode::Create)
            .unwrap()
            .unwrap();
        assert!(
            r.put("m.json", b"2".to_vec(), PutMode::Create)
                .unwrap()
                .is_err()
        );
        let v2 = r
            .put("m.json", b"2".to_vec(), PutMode::Update(v1.clone()))
            .unwrap()
            .unwrap();
        // The version read before the other writer's commit no longer matches.
        assert!(
            r.put("m.json", b"3".to_vec(), PutMode::Update(v1))
                .unwrap()
                .is_err()
        );
        assert!(
            r.put("m.json", b"3".to_vec(), PutMode::Update(v2))
                .unwrap()
                .is_ok()
        );
        assert_eq!(&r.get("m.json").unwrap().unwrap().0[..], b"3");
    }

    #[test]
    fn the_lock_is_exclusive_and_released_on_drop() {
        let r = remote();
        let held = r.lock("a", false).unwrap();
        let e = r.lock("b", false).unwrap_err();
        assert!(e.to_string().contains("locked by another grasp run"), "{e}");
        assert!(r.lock("c", true).is_err(), "a shard lease while locked");
        drop(held);
        assert!(r.get(EXCLUSIVE).unwrap().is_none());
        drop(r.lock("d", false).unwrap());
    }

    #[test]
    fn a_live_lock_of_another_process_holds_and_a_stale_one_is_taken_over() {
        let r = remote();
        // A live holder: this host, a process that exists (pid 1), lease in the future.
        r.put(EXCLUSIVE, record(1, now_us() + 60_000_000), PutMode::Create)
            .unwrap()
            .unwrap();
        assert!(r.lock("a", false).is_err());
        // Its lease expired: taken over.
        r.put(EXCLUSIVE, record(1, now_us() - 1), PutMode::Overwrite)
            .unwrap()
            .unwrap();
        drop(r.lock("b", false).unwrap());
        // A holder on this host whose process is gone: taken over before its lease ends.
        r.put(
            EXCLUSIVE,
            record(u32::MAX - 7, now_us() + 60_000_000),
            PutMode::Create,
        )
        .unwrap()
        .unwrap();
        drop(r.lock("c", false).unwrap());
    }

    #[test]
    fn shard_leases_are_shared_and_keep_an_exclusive_run_out() {
        let r = remote();
        let a = r.lock("s1", true).unwrap();
        let b = r.lock("s2", true).unwrap();
        let e = r.lock("x", false).unwrap_err();
        assert!(e.to_string().contains("shard"), "{e}");
        // The refused run left no lock behind.
        assert!(r.get(EXCLUSIVE).unwrap().is_none());
        drop((a, b));
        drop(r.lock("y", false).unwrap());
    }

    #[test]
    fn uploads_and_downloads_keep_every_file_and_shards_count_only_with_a_marker() {
        let r = remote();
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        std::fs::create_dir_all(src.join("grasps")).unwrap();
        std::fs::write(src.join("grasps/part-00000.parquet"), b"p0").unwrap();
        std::fs::write(src.join("recipe.json"), b"{}").unwrap();
        std::fs::write(src.join(".hidden"), b"x").unwrap();
        let files = r.upload_dir(&src, "stages/o/v-1").unwrap();
        assert_eq!(files, ["grasps/part-00000.parquet", "recipe.json"]);
        let dest = dir.path().join("copy");
        r.download_dir("stages/o/v-1", None, &dest).unwrap();
        assert_eq!(
            std::fs::read(dest.join("grasps/part-00000.parquet")).unwrap(),
            b"p0"
        );
        assert!(!dest.join(".hidden").exists());

        // A shard uploaded without its marker (killed) is not complete; with it, it is.
        let root = "stages/o/shards/fp";
        r.upload_dir(&src, &format!("{root}/0-of-2/dead")).unwrap();
        let got = r.fetch_shards(root, &dir.path().join("shards")).unwrap();
        assert!(got.is_empty());
        r.publish_shard(&format!("{root}/1-of-2"), "run", &src)
            .unwrap();
        let got = r.fetch_shards(root, &dir.path().join("shards")).unwrap();
        assert_eq!(got.into_iter().collect::<Vec<_>>(), ["1-of-2"]);
        assert!(dir.path().join("shards/1-of-2/recipe.json").exists());
        // Pruning keeps the marked attempt only, and drops other fingerprints.
        r.upload_dir(&src, "stages/o/shards/old/0-of-2/x").unwrap();
        r.prune_shards("stages/o/shards", "fp").unwrap();
        let left = r.list("stages/o/shards").unwrap();
        assert!(
            left.iter()
                .all(|p| p.starts_with("stages/o/shards/fp/1-of-2")),
            "{left:?}"
        );
        assert!(!left.is_empty());
    }
}
