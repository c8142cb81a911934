//! The user-facing error messages of `grasp run`, `grasp status` and `grasp sql`, as the binary
//! prints them (`error: {e:#}` and the stage logs on stderr): each cause exactly once (issue 15),
//! snapshotted with the temporary folder, version folders, run ids and times redacted.

use std::path::{Path, PathBuf};
use std::process::Command;

fn grasp(dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_grasp"));
    c.current_dir(dir)
        .env_remove("GRASP_LOG")
        .env("NO_COLOR", "1")
        .env("RAYON_NUM_THREADS", "1");
    c
}

/// Runs a command that must fail with exit code 2 and returns its stderr.
fn fails(c: &mut Command) -> String {
    let out = c.output().unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(out.status.code(), Some(2), "{c:?}: {stderr}");
    stderr
}

/// The message of the line that starts with `error: ` (the last thing printed; DataFusion's
/// messages go on over several lines).
fn error_message(stderr: &str) -> &str {
    let at = if stderr.starts_with("error: ") {
        0
    } else {
        stderr.find("\nerror: ").expect("an error line") + 1
    };
    &stderr[at + "error: ".len()..]
}

/// Each cause once: no two `: `-separated parts of the error message are equal, and no cause
/// is repeated inside a longer part.
#[track_caller]
fn assert_each_cause_once(stderr: &str) {
    let message = error_message(stderr).trim_end();
    let parts: Vec<&str> = message.split(": ").map(str::trim).collect();
    // A short part (a stage name) may well occur inside a longer one.
    let repeats = |x: &str, y: &str| x.len() > 12 && y.contains(x);
    for (i, a) in parts.iter().enumerate() {
        for b in &parts[i + 1..] {
            assert!(
                !(repeats(a, b) || repeats(b, a)),
                "`{a}` and `{b}` repeat a cause in: {message}"
            );
        }
    }
}

/// Snapshot settings that redact what changes from run to run.
fn settings(dir: &Path) -> insta::Settings {
    let mut s = insta::Settings::clone_current();
    let mut paths = vec![dir.to_path_buf()];
    if let Ok(c) = dir.canonicalize() {
        paths.push(c);
    }
    for p in paths {
        s.add_filter(&regex_escape(&p.display().to_string()), "[TMP]");
    }
    s.add_filter(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?Z", "[TIME]");
    s.add_filter(r"v-[0-9a-f]+-[0-9a-f]+", "v-[RUN]");
    s.add_filter(r"fingerprint [0-9a-f]{16,}", "fingerprint [HASH]");
    s.add_filter(r"in \d+(\.\d+)? s\b", "in [SECONDS] s");
    s
}

fn regex_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if "\\.+*?()|[]{}^$#&-~".contains(c) {
            out.push('\\');
        }
        out.push(c);
    }
    out
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(&p, text).unwrap();
    p
}

/// Errors that need no data: the pipeline file, the workspace and the query.
#[test]
fn pipeline_workspace_and_query_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let _guard = settings(d).bind_to_scope();

    write(
        d,
        "unknown_key.yaml",
        "workspace: ws\nstages:\n  a:\n    kind: ingest\n    parms: { format: cornell, root: x }\n",
    );
    let e = fails(grasp(d).args(["run", "unknown_key.yaml"]));
    assert_each_cause_once(&e);
    insta::assert_snapshot!("run_unknown_key", e);
    let e = fails(grasp(d).args(["status", "unknown_key.yaml"]));
    assert_each_cause_once(&e);
    insta::assert_snapshot!("status_unknown_key", e);

    let e = fails(grasp(d).args(["run", "missing.yaml"]));
    assert_each_cause_once(&e);
    insta::assert_snapshot!("run_missing_pipeline", e);
    let e = fails(grasp(d).args(["status", "missing.yaml"]));
    assert_each_cause_once(&e);
    insta::assert_snapshot!("status_missing_pipeline", e);

    // A committed manifest that is not JSON: status and sql name it, with the parse error once.
    write(
        d,
        "p.yaml",
        "workspace: ws\nstages:\n  a: { kind: ingest, params: { format: cornell, root: x } }\n",
    );
    write(d, "ws/stages/a/MANIFEST.json", "{ \"version\": ");
    let e = fails(grasp(d).args(["status", "p.yaml"]));
    assert_each_cause_once(&e);
    assert_eq!(error_message(&e).matches("MANIFEST.json").count(), 1, "{e}");
    insta::assert_snapshot!("status_corrupt_manifest", e);
    let e = fails(grasp(d).args(["sql", "-w", "ws", "SELECT 1"]));
    assert_each_cause_once(&e);
    insta::assert_snapshot!("sql_corrupt_manifest", e);

    let e = fails(grasp(d).args(["sql", "-w", "nowhere", "SELECT 1"]));
    assert_each_cause_once(&e);
    insta::assert_snapshot!("sql_missing_workspace", e);

    // DataFusion nests a wrong column's error three deep; it used to be printed three times.
    std::fs::create_dir_all(d.join("empty")).unwrap();
    let e = fails(grasp(d).args(["sql", "-w", "empty", "SELECT split FROM (SELECT 1 AS a)"]));
    assert_each_cause_once(&e);
    assert_eq!(
        error_message(&e).matches("No field named split").count(),
        1,
        "{e}"
    );
    insta::assert_snapshot!("sql_wrong_column_subquery", e);
}

/// Errors of a real workspace (the Cornell samples, ingested and split): a wrong column of a
/// union table, and a stage whose input part is corrupt or missing.
#[test]
fn stage_and_query_errors_over_a_workspace() {
    let Some(data) = grasp_io::sample_data::root_with("cornell") else {
        return;
    };
    let data = data.canonicalize().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut settings = settings(d);
    settings.add_filter(&regex_escape(&data.display().to_string()), "[DATA]");
    let _guard = settings.bind_to_scope();
    let p = write(
        d,
        "p.yaml",
        &format!(
            "workspace: ws\nstages:\n  cornell: {{ kind: ingest, params: {{ format: cornell, root: {} }} }}\n  splits: {{ kind: split, inputs: [cornell], params: {{ k: 3, seed: 1 }} }}\n",
            data.join("cornell").display()
        ),
    );
    let out = grasp(d).arg("--quiet").arg("run").arg(&p).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let e = fails(grasp(d).args(["sql", "-w", "ws", "SELECT split FROM scenes"]));
    assert_each_cause_once(&e);
    assert_eq!(
        error_message(&e).matches("No field named split").count(),
        1,
        "{e}"
    );
    insta::assert_snapshot!("sql_wrong_column", e);

    // The committed scenes part of `cornell`, which `splits` reads.
    let version = std::fs::read_dir(d.join("ws/stages/cornell"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir())
        .unwrap();
    let part = std::fs::read_dir(version.join("scenes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "parquet"))
        .unwrap();
    let rerun = |d: &Path| {
        fails(
            grasp(d)
                .args(["--quiet", "run", "--only", "splits", "--force", "splits"])
                .arg("p.yaml"),
        )
    };

    std::fs::write(&part, b"not a parquet file").unwrap();
    let e = rerun(d);
    assert_each_cause_once(&e);
    assert_eq!(error_message(&e).matches("part-").count(), 1, "{e}");
    insta::assert_snapshot!("run_corrupt_input", e);

    std::fs::remove_file(&part).unwrap();
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(d.join("gone.parquet"), &part).unwrap();
        let e = rerun(d);
        assert_each_cause_once(&e);
        assert_eq!(
            error_message(&e)
                .matches("No such file or directory")
                .count(),
            1,
            "{e}"
        );
        insta::assert_snapshot!("run_missing_input", e);
    }
}
