//! Workspaces on real object-store servers, S3 (moto's server) and Azure Blob Storage
//! (Azurite): commit, skip on rerun, `grasp status`, `grasp sql` over `s3://` and `az://`, a
//! SIGKILL during a part upload and during the manifest put, the lock, and shards from separate
//! processes (each with its own cache, as on separate hosts) merged in the store.
//!
//! Servers: `$GRASP_TEST_S3_ENDPOINT` when `.ci/run` started moto, else one started here
//! (`python3 -m pip install 'moto[server]'`); Azurite on 127.0.0.1:10000 when one listens there,
//! else one started here (`npm install -g azurite`; containers are made with
//! `python3 -m pip install azure-storage-blob`). Without them the tests print a notice and pass,
//! except under CI (`$CI` set), where they fail. GCS has no emulator here.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, OnceLock};

use grasp_io::Workspace;
use grasp_io::remote::Remote;
use grasp_schema::{GraspRecord, SceneRecord};

/// The small pipeline of the scheduler checks (4 scenes, 3 trials each; both stages shardable),
/// the one `deploy/slurm/test-array.sh` runs under a real Slurm.
const PIPELINE: &str = include_str!("../../../deploy/slurm/array-check.yaml");

/// The object stores the tests run against: S3 (moto's server) and Azure Blob Storage
/// (Azurite, Microsoft's emulator).
#[derive(Clone, Copy, PartialEq, Debug)]
enum Store {
    S3,
    Azure,
}

/// Azurite's well-known development account key (public, in Microsoft's documentation).
const AZURITE_KEY: &str =
    "Eby8vdM02xNOcqFlqUwJPLlmEtlCDXJ1OUzFT50uSRZ6IFsuFq2UVErCz4I6tq/K1SZFPTOtr/KBHBeksoGMGw==";
const AZURITE_ACCOUNT: &str = "devstoreaccount1";
/// Azurite's blob port: fixed, since `object_store`'s emulator mode reads it from
/// `AZURITE_BLOB_STORAGE_URL` (default this port) in every process, this one included.
const AZURITE_PORT: u16 = 10000;

/// A server, started for this test process unless `.ci/run` started one. It runs under a
/// Python parent that stops it when this process's end of its stdin closes.
struct Server {
    store: Store,
    endpoint: String,
    _keeper: Option<Child>,
}

fn listening(port: u16) -> bool {
    std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
}

/// Starts `argv` under a Python keeper and waits for `port` to listen.
fn keep(argv: &[String], port: u16) -> Option<Child> {
    let keeper = "import subprocess, sys, time, socket\n\
        try:\n    p = subprocess.Popen(sys.argv[2:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n\
        except OSError:\n    sys.exit(3)\n\
        for _ in range(200):\n\
        \x20   try:\n        socket.create_connection(('127.0.0.1', int(sys.argv[1])), 0.2).close(); break\n\
        \x20   except OSError:\n        time.sleep(0.05)\n\
        print('ready', flush=True)\nsys.stdin.read()\np.kill()\np.wait()\n";
    let mut child = Command::new("python3")
        .arg("-c")
        .arg(keeper)
        .arg(port.to_string())
        .args(argv)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    if line.trim() != "ready" || !listening(port) {
        let _ = child.kill();
        let _ = child.wait();
        return None;
    }
    Some(child)
}

fn start(store: Store) -> Option<Server> {
    match store {
        Store::S3 => {
            if let Ok(endpoint) = std::env::var("GRASP_TEST_S3_ENDPOINT") {
                return Some(Server {
                    store,
                    endpoint,
                    _keeper: None,
                });
            }
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port();
            let argv =
                ["moto_server", "-H", "127.0.0.1", "-p", &port.to_string()].map(str::to_owned);
            let keeper = keep(&argv, port)?;
            Some(Server {
                store,
                endpoint: format!("http://127.0.0.1:{port}"),
                _keeper: Some(keeper),
            })
        }
        Store::Azure => {
            let endpoint = format!("http://127.0.0.1:{AZURITE_PORT}");
            if listening(AZURITE_PORT) {
                return Some(Server {
                    store,
                    endpoint,
                    _keeper: None,
                });
            }
            let argv = [
                "azurite-blob",
                "--blobHost",
                "127.0.0.1",
                "--blobPort",
                &AZURITE_PORT.to_string(),
                "--inMemoryPersistence",
                "--silent",
                "--skipApiVersionCheck",
            ]
            .map(str::to_owned);
            let keeper = keep(&argv, AZURITE_PORT)?;
            Some(Server {
                store,
                endpoint,
                _keeper: Some(keeper),
            })
        }
    }
}

fn server(store: Store) -> Option<&'static Server> {
    static S3: OnceLock<Option<Server>> = OnceLock::new();
    static AZURE: OnceLock<Option<Server>> = OnceLock::new();
    match store {
        Store::S3 => S3.get_or_init(|| start(store)).as_ref(),
        Store::Azure => AZURE.get_or_init(|| start(store)).as_ref(),
    }
}

/// The server, or `None` with a notice (a failure under CI).
fn store_server(store: Store) -> Option<&'static Server> {
    let s = server(store);
    if s.is_none() {
        let how = match store {
            Store::S3 => {
                "moto: python3 -m pip install 'moto[server]' (or set GRASP_TEST_S3_ENDPOINT)"
            }
            Store::Azure => {
                "Azurite: npm install -g azurite, and python3 -m pip install azure-storage-blob"
            }
        };
        assert!(
            std::env::var_os("CI").is_none(),
            "no {store:?} server: install {how}"
        );
        eprintln!("notice: {how} missing; {store:?} workspace tests skipped");
    }
    s
}

impl Server {
    /// Creates a bucket (moto takes unsigned requests) or a container (Azurite needs a signed
    /// one: through Azure's Python SDK).
    fn bucket(&self, name: &str) {
        match self.store {
            Store::S3 => {
                let host = self.endpoint.trim_start_matches("http://");
                let mut conn = std::net::TcpStream::connect(host).unwrap();
                write!(
                    conn,
                    "PUT /{name} HTTP/1.1\r\nHost: {host}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
                )
                .unwrap();
                let mut reply = String::new();
                conn.read_to_string(&mut reply).unwrap();
                assert!(reply.starts_with("HTTP/1.1 200"), "{reply}");
            }
            Store::Azure => {
                let conn = format!(
                    "DefaultEndpointsProtocol=http;AccountName={AZURITE_ACCOUNT};AccountKey={AZURITE_KEY};BlobEndpoint={}/{AZURITE_ACCOUNT};",
                    self.endpoint
                );
                let out = Command::new("python3")
                    .args([
                        "-c",
                        "import sys\nfrom azure.storage.blob import BlobServiceClient\nBlobServiceClient.from_connection_string(sys.argv[1]).create_container(sys.argv[2])",
                        &conn,
                        name,
                    ])
                    .output()
                    .unwrap();
                ok(
                    &out,
                    "creating the container (needs python3 -m pip install azure-storage-blob)",
                );
            }
        }
    }

    fn url(&self, bucket: &str) -> String {
        match self.store {
            Store::S3 => format!("s3://{bucket}/ws"),
            Store::Azure => format!("az://{bucket}/ws"),
        }
    }

    /// The store's own environment variables for a `grasp` process.
    fn env(&self, cmd: &mut Command) {
        match self.store {
            Store::S3 => cmd
                .env("AWS_ENDPOINT", &self.endpoint)
                .env("AWS_ALLOW_HTTP", "true")
                .env("AWS_ACCESS_KEY_ID", "test")
                .env("AWS_SECRET_ACCESS_KEY", "test")
                .env("AWS_REGION", "us-east-1"),
            Store::Azure => cmd
                .env("AZURE_STORAGE_USE_EMULATOR", "true")
                .env("AZURE_STORAGE_ACCOUNT_NAME", AZURITE_ACCOUNT)
                .env("AZURE_STORAGE_ACCOUNT_KEY", AZURITE_KEY),
        };
    }

    /// The workspace as the test process reads it, with its own cache.
    fn workspace(&self, bucket: &str, cache: &Path) -> Workspace {
        let store: Arc<dyn object_store::ObjectStore> = match self.store {
            Store::S3 => Arc::new(
                object_store::aws::AmazonS3Builder::new()
                    .with_bucket_name(bucket)
                    .with_endpoint(&self.endpoint)
                    .with_allow_http(true)
                    .with_access_key_id("test")
                    .with_secret_access_key("test")
                    .with_region("us-east-1")
                    .build()
                    .unwrap(),
            ),
            Store::Azure => Arc::new(
                object_store::azure::MicrosoftAzureBuilder::new()
                    .with_use_emulator(true)
                    .with_account(AZURITE_ACCOUNT)
                    .with_access_key(AZURITE_KEY)
                    .with_container_name(bucket)
                    .build()
                    .unwrap(),
            ),
        };
        let url = url::Url::parse(&format!("{}/", self.url(bucket))).unwrap();
        Workspace::with_remote(Remote::with_store(url, store), cache)
    }
}

/// A test's bucket and folder: the pipeline file, caches, a local twin workspace.
struct Case {
    dir: tempfile::TempDir,
    bucket: String,
    server: &'static Server,
}

impl Case {
    fn new(server: &'static Server, name: &str) -> Case {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("pipeline.yaml"), PIPELINE).unwrap();
        let bucket = format!("{name}-{}", std::process::id());
        server.bucket(&bucket);
        Case {
            dir,
            bucket,
            server,
        }
    }

    fn url(&self) -> String {
        self.server.url(&self.bucket)
    }

    /// `grasp ARGS` with the store's environment and the cache `cache` (one per "host").
    fn grasp(&self, cache: &str, args: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_grasp"));
        self.server.env(&mut c);
        c.args(args)
            .current_dir(self.dir.path())
            .env("GRASP_CACHE_DIR", self.dir.path().join(cache))
            .env_remove("GRASP_WORKSPACE")
            .env_remove(grasp_io::remote::PAUSE_ENV);
        c
    }

    fn run(&self, cache: &str, extra: &[&str]) -> String {
        let url = self.url();
        let mut args = vec!["run", "pipeline.yaml", "-w", url.as_str(), "--quiet"];
        args.extend_from_slice(extra);
        ok(&self.grasp(cache, &args).output().unwrap(), "grasp run")
    }

    fn sql(&self, cache: &str, query: &str) -> String {
        let url = self.url();
        ok(
            &self
                .grasp(cache, &["sql", "-w", &url, "--format", "csv", query])
                .output()
                .unwrap(),
            "grasp sql",
        )
    }

    /// The same pipeline in a local folder: the reference for the store's tables.
    fn local_run(&self) -> Workspace {
        let out = Command::new(env!("CARGO_BIN_EXE_grasp"))
            .args(["run", "pipeline.yaml", "--quiet"])
            .current_dir(self.dir.path())
            .env_remove("GRASP_WORKSPACE")
            .output()
            .unwrap();
        ok(&out, "local run");
        Workspace::new(self.dir.path().join("ws"))
    }

    /// The test process's view of the store, with a fresh cache.
    fn store_view(&self, cache: &str) -> Workspace {
        self.server
            .workspace(&self.bucket, &self.dir.path().join(cache))
    }

    /// Every object of the store with its bytes.
    fn objects(&self) -> Vec<(String, Vec<u8>)> {
        let ws = self.store_view("objects-cache");
        let remote = ws.remote().unwrap();
        remote
            .list("")
            .unwrap()
            .into_iter()
            .map(|rel| {
                let bytes = remote.get(&rel).unwrap().unwrap().0.to_vec();
                (rel, bytes)
            })
            .collect()
    }
}

fn ok(out: &std::process::Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn digests(ws: &Workspace) -> Vec<(String, Option<String>)> {
    ws.outputs()
        .unwrap()
        .into_iter()
        .map(|(name, m)| (name, m.content_digest))
        .collect()
}

fn rows<R: grasp_schema::Record + std::fmt::Debug>(
    ws: &Workspace,
    stage: &str,
    table: &str,
) -> Vec<String> {
    let m = ws.read_manifest(stage).unwrap().expect("committed");
    let dir = ws.version_dir(stage, &m).unwrap().join(table);
    let mut rows: Vec<String> = grasp_io::read_records::<R>(&dir)
        .unwrap()
        .iter()
        .map(|r| format!("{r:?}"))
        .collect();
    rows.sort();
    rows
}

/// Starts `cmd` paused at `point`, waits until it says so, and returns it.
fn paused(mut cmd: Command, point: &str) -> Child {
    cmd.env(grasp_io::remote::PAUSE_ENV, point)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = BufReader::new(stderr).lines();
    let want = format!("grasp: paused at {point}");
    loop {
        match lines.next() {
            Some(Ok(line)) if line.contains(&want) => break,
            Some(Ok(_)) => {}
            _ => panic!(
                "the run ended before pausing at {point}: {:?}",
                child.wait()
            ),
        }
    }
    // Keep draining stderr so the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    child
}

fn sigkill(mut child: Child) {
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap(); // reaped: its pid is gone, as after a crash
}

fn a_pipeline_in_a_store_commits_skips_and_answers_sql(store: Store) {
    let Some(server) = store_server(store) else {
        return;
    };
    let case = Case::new(server, "commit");
    let out = case.run("host-a", &[]);
    assert!(out.contains("done"), "{out}");
    // Byte for byte the tables of the same pipeline in a local folder.
    let local = case.local_run();
    let remote = case.store_view("check-cache");
    assert_eq!(digests(&remote), digests(&local));
    assert_eq!(digests(&remote).len(), 2);

    // Rerun, from this cache and from another host's empty one: nothing to do.
    for cache in ["host-a", "host-b"] {
        let out = case.run(cache, &[]);
        assert_eq!(out.matches("skipped").count(), 2, "{cache}: {out}");
    }
    let url = case.url();
    let status = ok(
        &case
            .grasp("host-c", &["status", "pipeline.yaml", "-w", &url])
            .output()
            .unwrap(),
        "grasp status",
    );
    assert_eq!(status.matches("fresh").count(), 2, "{status}");

    // SQL over s3:// (az://) gives what it gives over the local folder.
    let q = "SELECT scene_id, count(*) AS n, sum(CAST(success AS INT)) AS ok FROM grasps GROUP BY scene_id ORDER BY scene_id";
    let from_s3 = case.sql("host-d", q);
    let from_local = ok(
        &Command::new(env!("CARGO_BIN_EXE_grasp"))
            .args(["sql", "-w", "ws", "--format", "csv", q])
            .current_dir(case.dir.path())
            .output()
            .unwrap(),
        "local sql",
    );
    assert_eq!(from_s3, from_local);
    assert_eq!(from_s3.lines().count(), 5, "{from_s3}");
    // The lineage of every run is in the store.
    let runs = case.sql(
        "host-d",
        "SELECT outcome, count(*) FROM runs GROUP BY outcome ORDER BY outcome",
    );
    assert_eq!(runs, "outcome,count(*)\ndone,2\nskipped,4\n");
    // `grasp sql` read the store, not a cache: host-d downloaded no table.
    let cached = case.dir.path().join("host-d");
    assert!(
        !walk(&cached).iter().any(|p| p.ends_with(".parquet")),
        "{:?}",
        walk(&cached)
    );
    // A forced stage on another host reads its input from the store and writes the same bytes.
    let before = digests(&remote);
    case.run("host-e", &["--force", "label"]);
    assert_eq!(digests(&case.store_view("check-cache-2")), before);
    // Released: no lock object is left.
    assert!(
        !case
            .objects()
            .iter()
            .any(|(rel, _)| rel.starts_with(".grasp/"))
    );
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        if e.path().is_dir() {
            out.extend(walk(&e.path()));
        } else {
            out.push(e.path());
        }
    }
    out
}

fn a_kill_during_a_part_upload_or_the_manifest_put_loses_nothing(store: Store) {
    let Some(server) = store_server(store) else {
        return;
    };
    let case = Case::new(server, "kill");
    case.run("host-a", &[]);
    let committed = case.objects();
    let url = case.url();
    for point in ["part-upload", "manifest-put"] {
        let child = paused(
            case.grasp(
                "host-a",
                &["run", "pipeline.yaml", "-w", &url, "--force", "sim"],
            ),
            point,
        );
        sigkill(child);
        let now = case.objects();
        // Every committed object is there with the same bytes; the killed run left only an
        // unreferenced version prefix (and its lock, logs and lineage).
        for (rel, bytes) in &committed {
            if rel.starts_with("stages/") {
                let found = now.iter().find(|(r, _)| r == rel);
                assert_eq!(found.map(|f| &f.1), Some(bytes), "{point}: {rel}");
            }
        }
        let stray: Vec<&String> = now
            .iter()
            .map(|(r, _)| r)
            .filter(|r| r.starts_with("stages/") && !committed.iter().any(|(c, _)| c == *r))
            .collect();
        assert!(
            !stray.is_empty(),
            "{point}: the killed run uploaded nothing"
        );
        assert!(
            stray.iter().all(|r| r.starts_with("stages/sim/v-")),
            "{point}: {stray:?}"
        );
        assert!(now.iter().any(|(r, _)| r == ".grasp/lock"), "{point}");
        // The next run takes over the dead run's lock, removes its version, and finds nothing
        // to do: the committed tables are the ones from before.
        let out = case.run("host-a", &[]);
        assert_eq!(out.matches("skipped").count(), 2, "{point}: {out}");
        let after = case.objects();
        let stages = |v: &[(String, Vec<u8>)]| -> Vec<(String, Vec<u8>)> {
            v.iter()
                .filter(|(r, _)| r.starts_with("stages/"))
                .cloned()
                .collect()
        };
        assert_eq!(stages(&after), stages(&committed), "{point}");
        assert!(
            !after.iter().any(|(r, _)| r.starts_with(".grasp/")),
            "{point}"
        );
    }
    // And a forced run now completes, with the same bytes.
    let before = digests(&case.store_view("c1"));
    case.run("host-a", &["--force", "sim"]);
    assert_eq!(digests(&case.store_view("c2")), before);
}

fn a_second_run_is_refused_while_the_first_holds_the_lock(store: Store) {
    let Some(server) = store_server(store) else {
        return;
    };
    let case = Case::new(server, "lock");
    case.run("host-a", &[]);
    let url = case.url();
    let holder = paused(
        case.grasp(
            "host-a",
            &["run", "pipeline.yaml", "-w", &url, "--force", "sim"],
        ),
        "manifest-put",
    );
    for (cache, extra) in [("host-b", vec![]), ("host-c", vec!["--shard", "0/2"])] {
        let mut args = vec!["run", "pipeline.yaml", "-w", url.as_str()];
        args.extend(extra);
        let out = case.grasp(cache, &args).output().unwrap();
        assert!(!out.status.success(), "{cache}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("is locked by another grasp run"), "{err}");
        assert!(err.contains(&format!("pid {}", holder.id())), "{err}");
    }
    sigkill(holder);
    // A shard lease keeps a plain run out too.
    let shard = paused(
        case.grasp(
            "host-d",
            &[
                "run",
                "pipeline.yaml",
                "-w",
                &url,
                "--shard",
                "0/2",
                "--force",
                "sim",
            ],
        ),
        "part-upload",
    );
    let out = case
        .grasp("host-e", &["run", "pipeline.yaml", "-w", &url])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("shard"), "{err}");
    sigkill(shard);
    let out = case.run("host-e", &[]);
    assert_eq!(out.matches("skipped").count(), 2, "{out}");
}

fn shards_from_separate_hosts_merge_in_the_store(store: Store) {
    let Some(server) = store_server(store) else {
        return;
    };
    let case = Case::new(server, "shards");
    let url = case.url();
    // Three shard processes at once, each with its own cache (as on its own host).
    let children: Vec<Child> = (0..3)
        .map(|i| {
            let shard = format!("{i}/3");
            case.grasp(
                &format!("node-{i}"),
                &[
                    "run",
                    "pipeline.yaml",
                    "-w",
                    &url,
                    "--quiet",
                    "--only",
                    "sim",
                    "--shard",
                    &shard,
                ],
            )
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
        })
        .collect();
    for c in children {
        ok(&c.wait_with_output().unwrap(), "shard");
    }
    // The merge, from a fourth host; then label, sharded the same way, and its merge.
    case.run("merger", &["--only", "sim"]);
    for i in 0..3 {
        let shard = format!("{i}/3");
        case.run(&format!("node-{i}"), &["--shard", &shard]);
    }
    let out = case.run("merger-2", &[]);
    assert!(out.contains("label") && out.contains("done"), "{out}");
    let store = case.store_view("check");
    let local = case.local_run();
    let scenes = rows::<SceneRecord>(&store, "sim", "scenes");
    assert_eq!(scenes.len(), 4);
    assert_eq!(scenes, rows::<SceneRecord>(&local, "sim", "scenes"));
    let grasps = rows::<GraspRecord>(&store, "label", "grasps");
    assert_eq!(grasps.len(), 12);
    assert_eq!(grasps, rows::<GraspRecord>(&local, "label", "grasps"));
    // The merged shards are gone from the store.
    assert!(!case.objects().iter().any(|(r, _)| r.contains("/shards/")));
}

/// Each test against each store.
macro_rules! on_every_store {
    ($($name:ident),*) => {
        mod s3 {
            $(#[test]
            fn $name() {
                super::$name(super::Store::S3);
            })*
        }
        mod azure {
            $(#[test]
            fn $name() {
                super::$name(super::Store::Azure);
            })*
        }
    };
}

on_every_store!(
    a_pipeline_in_a_store_commits_skips_and_answers_sql,
    a_kill_during_a_part_upload_or_the_manifest_put_loses_nothing,
    a_second_run_is_refused_while_the_first_holds_the_lock,
    shards_from_separate_hosts_merge_in_the_store
);
