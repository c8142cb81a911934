//! The `grasp` binary end to end: help text, schema check, a pipeline over the real samples,
//! SQL and inspect over its workspace, error messages, determinism across thread counts.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn grasp() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_grasp"));
    c.env_remove("GRASP_LOG").env("NO_COLOR", "1");
    c
}

fn run_ok(c: &mut Command) -> Output {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{c:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn stdout(out: &Output) -> String {
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The shared sample data (see [`grasp_io::sample_data`]), made absolute.
fn sample_data() -> Option<PathBuf> {
    grasp_io::sample_data::root_with("jacquard").map(|d| d.canonicalize().unwrap())
}

#[test]
fn help_texts() {
    insta::assert_snapshot!("help", stdout(&run_ok(grasp().arg("--help"))));
    insta::assert_snapshot!("run_help", stdout(&run_ok(grasp().args(["run", "--help"]))));
    insta::assert_snapshot!("kinds", stdout(&run_ok(grasp().arg("kinds"))));
}

/// `schemas/` must be what the code generates: `grasp schema --write schemas` updates it.
#[test]
fn committed_schemas_are_up_to_date() {
    let out = grasp()
        .args(["schema", "--check"])
        .arg(repo().join("schemas"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json = stdout(&run_ok(grasp().args(["schema", "grasps"])));
    assert!(json.contains("\"theta_rad\""), "{json}");
}

fn pipeline(dir: &Path, data: &Path) -> PathBuf {
    let yaml = format!(
        "workspace: ws\nstages:\n  jacquard: {{ kind: ingest, params: {{ format: jacquard, root: {j} }} }}\n  cornell: {{ kind: ingest, params: {{ format: cornell, root: {c} }} }}\n  splits: {{ kind: split, inputs: [jacquard, cornell], params: {{ k: 3, seed: 1 }} }}\n",
        j = data.join("jacquard").display(),
        c = data.join("cornell").display()
    );
    let p = dir.join("pipeline.yaml");
    std::fs::write(&p, yaml).unwrap();
    p
}

#[test]
fn a_pipeline_runs_skips_and_answers_sql() {
    let Some(data) = sample_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let p = pipeline(dir.path(), &data);
    let first = stdout(&run_ok(grasp().arg("run").arg(&p)));
    assert!(
        first.contains("jacquard  ingest  done    grasps=2172 scenes=18"),
        "{first}"
    );
    let second = stdout(&run_ok(grasp().arg("run").arg(&p)));
    assert_eq!(second.matches("skipped").count(), 3, "{second}");
    let status = stdout(&run_ok(grasp().arg("status").arg(&p)));
    assert_eq!(status.matches("fresh").count(), 3, "{status}");

    let ws = dir.path().join("ws");
    let q = |sql: &str, format: &str| {
        stdout(&run_ok(
            grasp()
                .args(["sql", "--format", format, "-w"])
                .arg(&ws)
                .arg(sql),
        ))
    };
    insta::assert_snapshot!(
        "sql_counts",
        q(
            "SELECT s.source, count(DISTINCT s.scene_id) AS scenes, count(g.scene_id) AS grasps FROM scenes s LEFT JOIN grasps g USING (scene_id) GROUP BY s.source ORDER BY s.source",
            "table"
        )
    );
    // Object-wise folds never put an object in two subsets of one fold.
    let leaks = q(
        "SELECT count(*) AS n FROM (SELECT sp.fold, s.object_id FROM splits sp JOIN scenes s USING (scene_id) GROUP BY sp.fold, s.object_id HAVING count(DISTINCT sp.subset) > 1)",
        "csv",
    );
    assert_eq!(leaks, "n\n0\n");
    let csv = q(
        "SELECT stage, outcome FROM runs ORDER BY stage, outcome",
        "csv",
    );
    assert_eq!(csv.lines().count(), 7, "{csv}");
    let json = q(
        "SELECT grasp_iou(x_px, y_px, width_px, jaw_px, theta_rad, x_px, y_px, width_px, jaw_px, theta_rad) AS iou FROM jacquard.grasps LIMIT 1",
        "json",
    );
    assert_eq!(json.trim(), r#"{"iou":1.0}"#);

    let out = grasp()
        .args(["sql", "-w"])
        .arg(&ws)
        .arg("DELETE FROM scenes")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("grasp sql is read-only"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let inspect = stdout(&run_ok(
        grasp()
            .args(["inspect", "-n", "1", "-w"])
            .arg(&ws)
            .arg("jacquard.grasps"),
    ));
    assert!(inspect.contains("rows:   2172"), "{inspect}");
    assert!(inspect.contains("theta_rad"), "{inspect}");
}

#[test]
fn same_seed_same_bytes_whatever_the_thread_count() {
    let Some(data) = sample_data() else { return };
    let mut digests = Vec::new();
    for threads in ["1", "2"] {
        let dir = tempfile::tempdir().unwrap();
        let p = pipeline(dir.path(), &data);
        run_ok(grasp().arg("run").arg(&p).env("RAYON_NUM_THREADS", threads));
        // Every Parquet part of every committed table, by path relative to its version folder.
        let mut files = Vec::new();
        let stages = dir.path().join("ws/stages");
        for stage in std::fs::read_dir(&stages).unwrap().flatten() {
            for version in std::fs::read_dir(stage.path())
                .unwrap()
                .flatten()
                .filter(|e| e.path().is_dir())
            {
                for table in std::fs::read_dir(version.path())
                    .unwrap()
                    .flatten()
                    .filter(|e| e.path().is_dir())
                {
                    for part in std::fs::read_dir(table.path()).unwrap().flatten() {
                        let rel = format!(
                            "{}/{}/{}",
                            stage.file_name().to_string_lossy(),
                            table.file_name().to_string_lossy(),
                            part.file_name().to_string_lossy()
                        );
                        files.push((rel, std::fs::read(part.path()).unwrap()));
                    }
                }
            }
        }
        files.sort();
        assert!(
            files.len() >= 5,
            "{:?}",
            files.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        digests.push(files);
    }
    assert_eq!(digests[0].len(), digests[1].len());
    for (a, b) in digests[0].iter().zip(&digests[1]) {
        assert_eq!(a.0, b.0);
        assert!(a.1 == b.1, "{} differs between 1 and 2 threads", a.0);
    }
}

#[test]
fn bad_pipelines_and_missing_files_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.yaml");
    std::fs::write(&p, "workspace: ws\nstages:\n  a:\n    kind: ingest\n    params: { format: jaquard, root: x }\n").unwrap();
    let out = grasp()
        .current_dir(dir.path())
        .args(["run", "bad.yaml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    insta::assert_snapshot!("bad_format", String::from_utf8_lossy(&out.stderr));
    let out = grasp()
        .current_dir(dir.path())
        .args(["run", "missing.yaml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    insta::assert_snapshot!("missing_file", String::from_utf8_lossy(&out.stderr));
    // A dataset root that does not exist fails the stage, naming the folder.
    std::fs::write(&p, "workspace: ws\nstages:\n  a: { kind: ingest, params: { format: cornell, root: nowhere } }\n").unwrap();
    let out = grasp()
        .current_dir(dir.path())
        .args(["--quiet", "run", "bad.yaml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("stages failed: a:") && err.contains("nowhere"),
        "{err}"
    );
}

/// The stage names of a pipeline file: the keys indented once under `stages:`.
fn stage_names(yaml: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut in_stages = false;
    for line in yaml.lines() {
        if !line.starts_with(' ') && !line.trim().is_empty() {
            in_stages = line.starts_with("stages:");
            continue;
        }
        let key = line.strip_prefix("  ").unwrap_or_default();
        if in_stages
            && !key.starts_with([' ', '#'])
            && let Some((name, _)) = key.split_once(':')
        {
            names.push(name.trim().to_owned());
        }
    }
    names
}

/// Every shipped pipeline (each `data/pipelines/*.yaml`) parses and validates (every param of
/// every stage) and `grasp status` lists each of its stages; so does a copy in a fresh folder,
/// where every file it points at (datasets, the reference's `ImageNet` weights) is missing:
/// status then says `missing` for every stage instead of failing.
#[test]
fn shipped_pipelines_validate() {
    let dir = repo().join("data/pipelines");
    let copies = tempfile::tempdir().unwrap();
    let copy_dir = copies.path().join("data/pipelines");
    std::fs::create_dir_all(&copy_dir).unwrap();
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "yaml") {
            continue;
        }
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let yaml = std::fs::read_to_string(&path).unwrap();
        let stages = stage_names(&yaml);
        assert!(stages.len() >= 3, "{name}: stages {stages:?}");
        let copy = copy_dir.join(&name);
        std::fs::write(&copy, &yaml).unwrap();
        for (file, fresh_copy) in [(&path, false), (&copy, true)] {
            let text = stdout(&run_ok(grasp().arg("status").arg(file)));
            let lines: Vec<&str> = text.lines().collect();
            assert_eq!(lines.len(), stages.len(), "{name}: {text}");
            for stage in &stages {
                let line = lines
                    .iter()
                    .find(|l| l.split_whitespace().next() == Some(stage.as_str()))
                    .unwrap_or_else(|| panic!("{name}: no status of `{stage}`:\n{text}"));
                if fresh_copy {
                    assert!(line.ends_with("missing"), "{name} (copy): {line}");
                }
            }
        }
        names.push(name);
    }
    names.sort();
    for shipped in ["quickstart.yaml", "reference.yaml"] {
        assert!(names.iter().any(|n| n == shipped), "{shipped} in {names:?}");
    }
    // The reference's header promises a search for the fine-tuning phase and the ImageNet
    // weights in use in `head` (not commented out), and `finetune` starts from the search.
    let reference = std::fs::read_to_string(dir.join("reference.yaml")).unwrap();
    assert!(
        reference.contains("kind: search"),
        "reference.yaml has no search stage"
    );
    assert!(
        reference
            .lines()
            .any(|l| l.trim_start().starts_with("weights: ")),
        "reference.yaml's weights line is not in use"
    );
    assert!(reference.contains("init_from: tune"));
}

/// `grasp predict` with the checkpoint of a tiny train stage: one rectangle inside the image
/// on stdout (text and JSON), the overlay written, bad input named.
#[test]
fn predict_prints_and_draws_the_rectangle() {
    let Some(data) = sample_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let root = data.join("jacquard/Jacquard_Samples/Samples");
    let p = dir.path().join("p.yaml");
    std::fs::write(
        &p,
        format!(
            "workspace: ws
stages:
  jacquard: {{ kind: ingest, params: {{ format: jacquard, root: {} }} }}
  tiny:
    kind: train
    inputs: [jacquard]
    params: {{ arch: {{ custom: {{ block: basic, layers: [1, 1, 1, 1], planes: 4 }} }}, image_size: 32,
              head_hidden: 8, epochs: 1, batch_size: 8, tensorboard: false, predictions: false }}
",
            root.display()
        ),
    )
    .unwrap();
    run_ok(grasp().arg("run").arg(&p));
    let stage = dir.path().join("ws/stages/tiny");
    let version = std::fs::read_dir(&stage)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir())
        .unwrap();
    let view = root.join("1a9fa4c269cfcc1b738e43095496b061/0_1a9fa4c269cfcc1b738e43095496b061");
    let rgb = view.with_file_name(format!(
        "{}_RGB.png",
        view.file_name().unwrap().to_string_lossy()
    ));
    let depth = view.with_file_name(format!(
        "{}_perfect_depth.tiff",
        view.file_name().unwrap().to_string_lossy()
    ));
    let drawn = dir.path().join("drawn.png");
    let text = stdout(&run_ok(
        grasp()
            .args(["predict", "--checkpoint"])
            .arg(&version)
            .arg(&rgb)
            .arg(&depth)
            .arg("--draw")
            .arg(&drawn),
    ));
    assert!(
        text.starts_with("x_px=") && text.contains("theta_rad="),
        "{text}"
    );
    assert!(image::open(&drawn).unwrap().width() >= 640);
    let json = stdout(&run_ok(
        grasp()
            .args(["predict", "--json", "--checkpoint"])
            .arg(&version)
            .arg(&rgb),
    ));
    let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    let x = v["x_px"].as_f64().unwrap();
    assert!((0.0..1024.0).contains(&x), "{v}");
    assert!(v["theta_rad"].as_f64().unwrap().abs() <= std::f64::consts::FRAC_PI_2);
    // A depth file of the wrong size is named in the error.
    let small = dir.path().join("small.tiff");
    image::ImageBuffer::<image::Luma<u16>, _>::new(4, 4)
        .save(&small)
        .unwrap();
    let out = grasp()
        .args(["predict", "--checkpoint"])
        .arg(&version)
        .arg(&rgb)
        .arg(&small)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("small.tiff"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
