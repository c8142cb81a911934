//! The engine's own tests, with small test-only stage kinds (they live here, not in the binary).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use grasp_engine::spec::SpecFile;
use grasp_engine::{
    Plan, Registry, RunOptions, StageContext, StageError, StageKind, StageOutcome, StageStatus,
};
use grasp_schema::{SplitRecord, Table};
use serde::{Deserialize, Serialize};

/// Writes `rows` split rows, in `batches` batches with `delay_ms` between them; shardable.
struct Count;

#[derive(Debug, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct CountParams {
    rows: u32,
    #[serde(default = "one")]
    batches: u32,
    #[serde(default)]
    delay_ms: u64,
    #[serde(default)]
    label: String,
}

fn one() -> u32 {
    1
}

impl StageKind for Count {
    type Params = CountParams;
    const KIND: &'static str = "count";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::SPLITS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: writes N rows"
    }
    fn shardable(&self) -> bool {
        true
    }
    fn validate(
        &self,
        p: &CountParams,
        _: &std::collections::BTreeMap<String, String>,
    ) -> Result<(), String> {
        if p.batches == 0 {
            Err("batches must be at least 1".into())
        } else {
            Ok(())
        }
    }
    fn run(&self, p: &CountParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut w = ctx.writer(Table::Splits)?;
        let per = p.rows.div_ceil(p.batches);
        for b in 0..p.batches {
            let rows: Vec<SplitRecord> = (b * per..((b + 1) * per).min(p.rows))
                .filter(|i| ctx.shard.is_none_or(|s| s.owns(*i as usize)))
                .map(|i| SplitRecord {
                    scene_id: format!("{}{i:06}", p.label),
                    scheme: "test".into(),
                    fold: 0,
                    subset: "train".into(),
                })
                .collect();
            w.write_records(&rows)?;
            std::thread::sleep(Duration::from_millis(p.delay_ms));
        }
        w.finish()?;
        ctx.info(format!("wrote {} rows", p.rows));
        Ok(())
    }
}

/// Copies every input's split rows.
struct Concat;

#[derive(Debug, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct ConcatParams {
    #[serde(default)]
    note: String,
}

impl StageKind for Concat {
    type Params = ConcatParams;
    const KIND: &'static str = "concat";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::SPLITS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new().required(Table::Splits.name())
    }
    fn describe(&self) -> &'static str {
        "test: concatenates inputs"
    }
    fn run(&self, _: &ConcatParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut w = ctx.writer(Table::Splits)?;
        for dir in ctx.input_tables(Table::Splits) {
            let rows: Vec<SplitRecord> = grasp_io::read_records(&dir)?;
            w.write_records(&rows)?;
        }
        w.finish()?;
        Ok(())
    }
}

/// Always fails (after writing something to staging).
struct Fail;

impl StageKind for Fail {
    type Params = ConcatParams;
    const KIND: &'static str = "fail";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::SPLITS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: fails"
    }
    fn run(&self, _: &ConcatParams, ctx: &StageContext) -> Result<(), StageError> {
        one_split_row(ctx)?;
        Err(StageError::msg("this stage always fails"))
    }
}

/// Writes one `splits` row into the stage's staging folder.
fn one_split_row(ctx: &StageContext) -> Result<(), StageError> {
    let mut w = ctx.writer(Table::Splits)?;
    w.write_records(&[SplitRecord {
        scene_id: "x".into(),
        scheme: "t".into(),
        fold: 0,
        subset: "train".into(),
    }])?;
    w.finish()?;
    Ok(())
}

/// Writes a split row per line of an external text file (a stand-in for a dataset).
struct Lines;

#[derive(Debug, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct LinesParams {
    path: PathBuf,
}

impl StageKind for Lines {
    type Params = LinesParams;
    const KIND: &'static str = "lines";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::SPLITS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: a row per line of a file"
    }
    fn source_paths(&self, p: &LinesParams, base_dir: &Path) -> Vec<PathBuf> {
        vec![base_dir.join(&p.path)]
    }
    fn run(&self, p: &LinesParams, ctx: &StageContext) -> Result<(), StageError> {
        let path = ctx.base_dir.join(&p.path);
        let text = std::fs::read_to_string(&path).map_err(|e| StageError::msg(e.to_string()))?;
        let rows: Vec<SplitRecord> = text
            .lines()
            .map(|l| SplitRecord {
                scene_id: l.to_owned(),
                scheme: "test".into(),
                fold: 0,
                subset: "train".into(),
            })
            .collect();
        let mut w = ctx.writer(Table::Splits)?;
        w.write_records(&rows)?;
        w.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Count)
        .register(Concat)
        .register(Fail)
        .register(Lines)
        .register(Undeclared);
    r
}

/// Writes `splits` while declaring it writes nothing: a broken contract.
struct Undeclared;

impl StageKind for Undeclared {
    type Params = ConcatParams;
    const KIND: &'static str = "undeclared";
    const WRITES: &'static [grasp_engine::Output] = &[];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: writes a table it does not declare"
    }
    fn run(&self, _: &ConcatParams, ctx: &StageContext) -> Result<(), StageError> {
        one_split_row(ctx)
    }
}

fn write_pipeline(dir: &Path, yaml: &str) -> PathBuf {
    let p = dir.join("pipeline.yaml");
    std::fs::write(&p, yaml).unwrap();
    p
}

fn plan(path: &Path) -> Plan {
    Plan::load(path, &registry()).unwrap()
}

fn quiet() -> RunOptions {
    RunOptions {
        quiet: true,
        ..RunOptions::default()
    }
}

fn outcomes(summary: &grasp_engine::RunSummary) -> Vec<(String, &'static str)> {
    summary
        .stages
        .iter()
        .map(|s| (s.stage.clone(), s.outcome.label()))
        .collect()
}

fn rows_of(plan: &Plan, output: &str) -> Vec<String> {
    let m = plan
        .workspace
        .read_manifest(output)
        .unwrap()
        .expect("committed");
    let dir = plan.workspace.table_dir(output, &m, "splits");
    let mut ids: Vec<String> = grasp_io::read_records::<SplitRecord>(&dir)
        .unwrap()
        .into_iter()
        .map(|r| r.scene_id)
        .collect();
    ids.sort();
    ids
}

const CHAIN: &str = "\
workspace: ws
stages:
  a: { kind: count, params: { rows: 10 } }
  b: { kind: count, params: { rows: 5, label: b } }
  c: { kind: concat, inputs: [a, b] }
  d: { kind: concat, inputs: [c] }
";

fn parse_err(yaml: &str) -> String {
    let file = match SpecFile::parse(Path::new("pipeline.yaml"), yaml.to_owned()) {
        Ok(f) => f,
        Err(e) => return e.to_string(),
    };
    Plan::from_spec(&file, &registry())
        .map(|_| ())
        .unwrap_err()
        .to_string()
}

#[test]
fn merge_keys_share_params_between_stages() {
    let yaml = "workspace: ws\nstages:\n  a: { kind: count, params: &p { rows: 7, label: x } }\n  b:\n    kind: count\n    params: { <<: *p, label: y }\n";
    let file = SpecFile::parse(Path::new("pipeline.yaml"), yaml.to_owned()).unwrap();
    let b = &file.spec.stages["b"].params;
    assert_eq!(b["rows"], serde_json::json!(7));
    assert_eq!(b["label"], serde_json::json!("y"));
    Plan::from_spec(&file, &registry()).unwrap();
    // An unknown key next to a merge is still refused, naming the stage.
    let bad = "workspace: ws\nstages:\n  a: { kind: count, params: &p { rows: 7 } }\n  b:\n    kind: count\n    params: { <<: *p, rowz: 1 }\n";
    assert!(parse_err(bad).contains("stage `b`"), "{}", parse_err(bad));
}

#[test]
fn parse_and_validation_errors_name_file_line_and_stage() {
    insta::assert_snapshot!("unknown_top_key", parse_err("workspace: ws\nstagez: {}\n"));
    insta::assert_snapshot!(
        "unknown_stage_key",
        parse_err("workspace: ws\nstages:\n  a:\n    kind: count\n    parms: { rows: 1 }\n")
    );
    insta::assert_snapshot!(
        "wrong_type",
        parse_err("workspace: ws\nstages:\n  a:\n    kind: count\n    inputs: 3\n")
    );
    insta::assert_snapshot!(
        "unknown_kind",
        parse_err("workspace: ws\nstages:\n  a: { kind: simulatee }\n")
    );
    insta::assert_snapshot!(
        "unknown_input",
        parse_err(
            "workspace: ws\nstages:\n  a: { kind: count, params: { rows: 1 } }\n  b: { kind: concat, inputs: [z] }\n"
        )
    );
    insta::assert_snapshot!(
        "missing_table_no_provider",
        parse_err("workspace: ws\nstages:\n  a: { kind: concat }\n")
    );
    insta::assert_snapshot!(
        "missing_table_provider_not_an_input",
        parse_err(
            "workspace: ws\nstages:\n  a: { kind: count, params: { rows: 1 } }\n  b: { kind: concat, inputs: [] }\n"
        )
    );
    insta::assert_snapshot!(
        "cycle",
        parse_err(
            "workspace: ws\nstages:\n  a: { kind: concat, inputs: [b] }\n  b: { kind: concat, inputs: [a] }\n"
        )
    );
    insta::assert_snapshot!(
        "two_stages_one_output",
        parse_err(
            "workspace: ws\nstages:\n  a: { kind: count, params: { rows: 1 } }\n  b: { kind: count, output: a, params: { rows: 1 } }\n"
        )
    );
    insta::assert_snapshot!(
        "bad_param_key",
        parse_err(
            "workspace: ws\nstages:\n  a:\n    kind: count\n    params: { rows: 1, rowz: 2 }\n"
        )
    );
    insta::assert_snapshot!(
        "bad_param_type",
        parse_err("workspace: ws\nstages:\n  a:\n    kind: count\n    params: { rows: many }\n")
    );
    insta::assert_snapshot!(
        "kind_validation",
        parse_err(
            "workspace: ws\nstages:\n  a:\n    kind: count\n    params: { rows: 1, batches: 0 }\n"
        )
    );
}

#[test]
fn dag_order_is_topological_and_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = "workspace: ws\nstages:\n  z: { kind: concat, inputs: [m, a] }\n  m: { kind: concat, inputs: [a] }\n  a: { kind: count, params: { rows: 1 } }\n  b: { kind: count, params: { rows: 1 } }\n";
    let p = plan(&write_pipeline(dir.path(), yaml));
    let order: Vec<&str> = p.stages.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(order, ["a", "b", "m", "z"]);
}

#[test]
fn fingerprints_change_with_params_and_inputs_only() {
    let dir = tempfile::tempdir().unwrap();
    let base = plan(&write_pipeline(dir.path(), CHAIN));
    let fp = |p: &Plan| {
        p.stages
            .iter()
            .map(|s| (s.name.clone(), s.fingerprint.clone()))
            .collect::<std::collections::BTreeMap<_, _>>()
    };
    let f0 = fp(&base);
    // Same meaning, other spelling: key order, comments, defaults written out.
    let same = "# a comment\nworkspace: ws\nstages:\n  b: { params: { label: b, rows: 5 }, kind: count }\n  a: { kind: count, params: { rows: 10, batches: 1 } }\n  c: { kind: concat, inputs: [a, b], description: people text }\n  d: { kind: concat, inputs: [c] }\n";
    assert_eq!(fp(&plan(&write_pipeline(dir.path(), same))), f0);
    // A param of `b` changes b, c, d but not a.
    let f1 = fp(&plan(&write_pipeline(
        dir.path(),
        &CHAIN.replace("rows: 5", "rows: 6"),
    )));
    assert_eq!(f1["a"], f0["a"]);
    for s in ["b", "c", "d"] {
        assert_ne!(f1[s], f0[s], "{s}");
    }
    // A param of `d` changes only d.
    let f2 = fp(&plan(&write_pipeline(
        dir.path(),
        &CHAIN.replace("inputs: [c] }", "inputs: [c], params: { note: x } }"),
    )));
    assert_eq!(
        (f2["a"].as_str(), f2["b"].as_str(), f2["c"].as_str()),
        (f0["a"].as_str(), f0["b"].as_str(), f0["c"].as_str())
    );
    assert_ne!(f2["d"], f0["d"]);
    // Dropping an input changes the stage.
    let f3 = fp(&plan(&write_pipeline(
        dir.path(),
        &CHAIN.replace("inputs: [a, b]", "inputs: [a]"),
    )));
    assert_ne!(f3["c"], f0["c"]);
}

#[test]
fn second_run_skips_and_an_edit_reruns_exactly_the_affected_stages() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_pipeline(dir.path(), CHAIN);
    let p = plan(&path);
    let s1 = grasp_engine::run(&p, &quiet()).unwrap();
    assert!(
        outcomes(&s1).iter().all(|(_, o)| *o == "done"),
        "{:?}",
        outcomes(&s1)
    );
    assert_eq!(rows_of(&p, "d").len(), 15);
    let s2 = grasp_engine::run(&p, &quiet()).unwrap();
    assert!(
        outcomes(&s2).iter().all(|(_, o)| *o == "skipped"),
        "{:?}",
        outcomes(&s2)
    );

    let path = write_pipeline(dir.path(), &CHAIN.replace("rows: 5", "rows: 7"));
    let p = plan(&path);
    let st = grasp_engine::status(&p).unwrap();
    assert_eq!(st[0].2, StageStatus::Fresh);
    assert_eq!(
        st[1].2,
        StageStatus::Stale("params changed: rows (5 → 7)".into())
    );
    assert_eq!(st[2].2, StageStatus::Stale("input `b` changed".into()));
    assert_eq!(st[3].2, StageStatus::Stale("input `c` changed".into()));
    let s3 = grasp_engine::run(&p, &quiet()).unwrap();
    assert_eq!(
        outcomes(&s3),
        [
            ("a".into(), "skipped"),
            ("b".into(), "done"),
            ("c".into(), "done"),
            ("d".into(), "done")
        ]
    );
    assert_eq!(rows_of(&p, "d").len(), 17);
    // Only the current version is kept.
    let versions: Vec<_> = std::fs::read_dir(p.workspace.output_dir("d"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("v-"))
        .collect();
    assert_eq!(versions.len(), 1);

    // Lineage: 4 done + 4 skipped + 3 done + 1 skipped.
    let runs: Vec<grasp_schema::RunRecord> =
        grasp_io::read_records(&p.workspace.runs_dir()).unwrap();
    assert_eq!(runs.len(), 12);
    assert_eq!(runs.iter().filter(|r| r.outcome == "done").count(), 7);
    assert!(runs.iter().all(|r| r.pipeline.ends_with("pipeline.yaml")));
    let log = runs
        .iter()
        .find(|r| r.stage == "a" && r.outcome == "done")
        .unwrap();
    let text = std::fs::read_to_string(p.workspace.root().join(&log.log_path)).unwrap();
    assert!(text.contains("wrote 10 rows"), "{text}");
}

/// Regression: source files entered the fingerprint by size and mtime, so a re-copied dataset
/// reran every stage that read it. Rewriting the same bytes or moving the whole project keeps
/// the stage fresh; a changed byte makes it stale with the reason.
#[test]
fn source_files_count_by_content_not_by_time_or_place() {
    let dir = tempfile::tempdir().unwrap();
    let project = dir.path().join("project");
    std::fs::create_dir_all(project.join("data")).unwrap();
    std::fs::write(project.join("data/items.txt"), "a\nb\n").unwrap();
    let yaml = "workspace: ws\nstages:\n  l: { kind: lines, params: { path: data/items.txt } }\n  c: { kind: concat, inputs: [l] }\n";
    let path = write_pipeline(&project, yaml);
    let s1 = grasp_engine::run(&plan(&path), &quiet()).unwrap();
    assert_eq!(outcomes(&s1), [("l".into(), "done"), ("c".into(), "done")]);

    std::thread::sleep(Duration::from_millis(20));
    std::fs::write(project.join("data/items.txt"), "a\nb\n").unwrap();
    let st = grasp_engine::status(&plan(&path)).unwrap();
    assert!(st.iter().all(|s| s.2 == StageStatus::Fresh), "{st:?}");

    // The whole project copied elsewhere (as a fresh clone with its data beside it would be).
    let moved = dir.path().join("moved");
    copy_tree(&project, &moved);
    let moved_path = moved.join("pipeline.yaml");
    let st = grasp_engine::status(&plan(&moved_path)).unwrap();
    assert!(st.iter().all(|s| s.2 == StageStatus::Fresh), "{st:?}");

    std::fs::write(moved.join("data/items.txt"), "a\nc\n").unwrap();
    let p = plan(&moved_path);
    let st = grasp_engine::status(&p).unwrap();
    assert_eq!(st[0].2, StageStatus::Stale("source files changed".into()));
    let s2 = grasp_engine::run(&p, &quiet()).unwrap();
    assert_eq!(outcomes(&s2), [("l".into(), "done"), ("c".into(), "done")]);
    assert_eq!(rows_of(&p, "c"), ["a", "c"]);
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}

/// A stage that writes a table its kind does not declare fails and commits nothing.
#[test]
fn a_table_outside_the_contract_is_not_committed() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_pipeline(
        dir.path(),
        "workspace: ws\nstages:\n  u: { kind: undeclared }\n",
    );
    let p = plan(&path);
    let failed = match grasp_engine::run(&p, &quiet()) {
        Err(e) => e.to_string(),
        Ok(s) => s.stages[0].outcome.label().to_owned(),
    };
    assert!(failed.contains("fail"), "{failed}");
    let st = grasp_engine::status(&p).unwrap();
    assert_ne!(st[0].2, StageStatus::Fresh);
    assert!(p.workspace.read_manifest("u").unwrap().is_none());
    let runs: Vec<grasp_schema::RunRecord> =
        grasp_io::read_records(&p.workspace.runs_dir()).unwrap();
    let failed = runs.iter().find(|r| r.stage == "u").unwrap();
    assert!(
        failed
            .error
            .as_deref()
            .is_some_and(|e| e
                .contains("wrote table `splits`, which its kind `undeclared` does not declare")),
        "{failed:?}"
    );
}

#[test]
fn force_only_from_and_dry_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(&write_pipeline(dir.path(), CHAIN));
    // --only on a fresh workspace: the inputs are missing.
    let s = grasp_engine::run(
        &p,
        &RunOptions {
            only: BTreeSet::from(["c".into()]),
            ..quiet()
        },
    )
    .unwrap();
    assert_eq!(outcomes(&s)[2], ("c".into(), "blocked"));
    // Dry run says what would happen and writes nothing.
    let s = grasp_engine::run(
        &p,
        &RunOptions {
            dry_run: true,
            ..quiet()
        },
    )
    .unwrap();
    assert_eq!(
        s.stages[0].outcome,
        StageOutcome::WouldRun("no committed output".into())
    );
    assert_eq!(s.stages[2].outcome.label(), "blocked");
    assert!(!p.workspace.output_dir("a").exists());

    grasp_engine::run(&p, &quiet()).unwrap();
    let s = grasp_engine::run(
        &p,
        &RunOptions {
            force: BTreeSet::from(["b".into()]),
            ..quiet()
        },
    )
    .unwrap();
    assert_eq!(
        outcomes(&s),
        [
            ("a".into(), "skipped"),
            ("b".into(), "done"),
            ("c".into(), "skipped"),
            ("d".into(), "skipped")
        ]
    );
    let s = grasp_engine::run(
        &p,
        &RunOptions {
            from: Some("c".into()),
            ..quiet()
        },
    )
    .unwrap();
    assert_eq!(
        outcomes(&s),
        [
            ("a".into(), "not selected"),
            ("b".into(), "not selected"),
            ("c".into(), "done"),
            ("d".into(), "done")
        ]
    );
    let s = grasp_engine::run(
        &p,
        &RunOptions {
            only: BTreeSet::from(["a".into()]),
            force: BTreeSet::from(["a".into()]),
            ..quiet()
        },
    )
    .unwrap();
    assert_eq!(outcomes(&s)[0], ("a".into(), "done"));
    assert!(
        s.stages[1..]
            .iter()
            .all(|s| s.outcome == StageOutcome::NotSelected)
    );
    let err = grasp_engine::run(
        &p,
        &RunOptions {
            only: BTreeSet::from(["nope".into()]),
            ..quiet()
        },
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "no stage `nope` in {} (stages: a, b, c, d)",
            p.path.display()
        )
    );
}

/// A rerun input with the same fingerprint but other bytes (changed stage code, `--force` of a
/// non-deterministic stage) makes its downstream stale; the same bytes do not (`--force b`
/// above leaves `c` skipped).
#[test]
fn an_input_rerun_with_other_results_makes_downstream_stale() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(&write_pipeline(dir.path(), CHAIN));
    grasp_engine::run(&p, &quiet()).unwrap();
    let mut m = p.workspace.read_manifest("b").unwrap().unwrap();
    assert_eq!(m.content_digest.as_ref().map(String::len), Some(64));
    let c = p.workspace.read_manifest("c").unwrap().unwrap();
    assert_eq!(c.input_digests.get("b"), m.content_digest.as_ref());
    // As if `b` had been rerun by newer code that writes other rows.
    m.content_digest = Some("0".repeat(64));
    p.workspace.write_manifest("b", &m).unwrap();
    let s = grasp_engine::run(
        &p,
        &RunOptions {
            dry_run: true,
            ..quiet()
        },
    )
    .unwrap();
    match &s.stages[2].outcome {
        StageOutcome::WouldRun(why) => {
            assert!(
                why.contains("input `b` was rerun with other results"),
                "{why}"
            );
        }
        other => panic!("{other:?}"),
    }
    let s = grasp_engine::run(&p, &quiet()).unwrap();
    assert_eq!(
        outcomes(&s),
        [
            ("a".into(), "skipped"),
            ("b".into(), "skipped"),
            ("c".into(), "done"),
            ("d".into(), "skipped")
        ]
    );
}

#[test]
fn a_failing_stage_blocks_its_downstream_and_keeps_old_output() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(&write_pipeline(dir.path(), CHAIN));
    grasp_engine::run(&p, &quiet()).unwrap();
    let before = rows_of(&p, "c");
    let p = plan(&write_pipeline(
        dir.path(),
        &CHAIN.replace("c: { kind: concat", "c: { kind: fail"),
    ));
    let err = grasp_engine::run(&p, &quiet()).unwrap_err();
    assert_eq!(err.to_string(), "stages failed: c: this stage always fails");
    // The committed `c` is the old one, untouched; `d` was blocked; nothing is left in staging.
    assert_eq!(rows_of(&p, "c"), before);
    assert_eq!(
        grasp_engine::status(&p).unwrap()[3].2,
        StageStatus::Stale("input `c` changed".into())
    );
    let staging = p.workspace.staging_dir();
    assert!(!staging.exists() || std::fs::read_dir(&staging).unwrap().count() == 0);
}

// ---- multi-process tests: the test binary re-runs itself as a `grasp run` child ----

const CHILD_ENV: &str = "GRASP_ENGINE_TEST_CHILD";

/// Entry point of child processes (does nothing in a normal test run).
#[test]
fn zz_child_process_entry() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        return;
    };
    let shard = std::env::var("GRASP_ENGINE_TEST_SHARD")
        .ok()
        .map(|s| grasp_engine::Shard::parse(&s).unwrap());
    let p = plan(Path::new(&path));
    match grasp_engine::run(&p, &RunOptions { shard, ..quiet() }) {
        Ok(_) => std::process::exit(0),
        Err(e) => {
            eprintln!("CHILD ERROR: {e}");
            std::process::exit(3)
        }
    }
}

fn child(path: &Path, shard: Option<&str>) -> Command {
    // The entry's name in the test binary: this module's path less the binary's name
    // (`engine::zz_child_process_entry` in `integration`).
    let entry = match module_path!().split_once("::") {
        Some((_, module)) => format!("{module}::zz_child_process_entry"),
        None => "zz_child_process_entry".to_owned(),
    };
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["--exact", &entry, "--nocapture", "--test-threads", "1"])
        .env(CHILD_ENV, path)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if let Some(s) = shard {
        c.env("GRASP_ENGINE_TEST_SHARD", s);
    }
    c
}

const SLOW: &str = "\
workspace: ws
stages:
  slow: { kind: count, params: { rows: 400, batches: 20, delay_ms: 15, label: ROWS } }
  after: { kind: concat, inputs: [slow] }
";

#[test]
fn sigkill_at_any_moment_keeps_the_committed_output_and_the_next_run_redoes_only_that_stage() {
    let dir = tempfile::tempdir().unwrap();
    // A committed first version with label `old`.
    let path = write_pipeline(dir.path(), &SLOW.replace("ROWS", "old"));
    let p = plan(&path);
    grasp_engine::run(&p, &quiet()).unwrap();
    let old_rows = rows_of(&p, "slow");
    assert_eq!(old_rows.len(), 400);
    // New params; kill the run at spread-out moments (seeded, so the test is repeatable).
    let path = write_pipeline(dir.path(), &SLOW.replace("ROWS", "new"));
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    for _ in 0..8 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let delay = Duration::from_millis(20 + state % 400);
        let mut c = child(&path, None).spawn().unwrap();
        std::thread::sleep(delay);
        c.kill().unwrap(); // SIGKILL
        let _ = c.wait();
        let p = plan(&path);
        // Whatever moment it died at, each output is a complete version: old or new.
        let rows = rows_of(&p, "slow");
        assert!(
            rows == old_rows || (rows.len() == 400 && rows.iter().all(|r| r.starts_with("new"))),
            "torn output after kill at {delay:?}"
        );
        if let Some(m) = p.workspace.read_manifest("after").unwrap() {
            assert_eq!(
                grasp_io::row_count(&p.workspace.table_dir("after", &m, "splits")).unwrap(),
                400
            );
        }
    }
    // The next run completes whatever was not committed, and nothing else.
    let p = plan(&path);
    let s = grasp_engine::run(&p, &quiet()).unwrap();
    for r in &s.stages {
        assert!(matches!(
            r.outcome,
            StageOutcome::Done | StageOutcome::Skipped
        ));
    }
    assert!(rows_of(&p, "slow").iter().all(|r| r.starts_with("new")));
    assert_eq!(rows_of(&p, "after"), rows_of(&p, "slow"));
    // And leftovers of killed runs are gone.
    let leftovers: Vec<_> = std::fs::read_dir(p.workspace.output_dir("slow"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(leftovers.len(), 2, "{leftovers:?}"); // MANIFEST.json and one version
}

#[test]
fn a_second_run_on_the_same_workspace_is_refused_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_pipeline(dir.path(), &SLOW.replace("ROWS", "x"));
    let mut c = child(&path, None).spawn().unwrap();
    // Wait until the child holds the lock (its log folder appears once it runs).
    let deadline = Instant::now() + Duration::from_secs(30);
    while !dir.path().join("ws/logs/slow").exists() {
        assert!(Instant::now() < deadline, "child never started");
        std::thread::sleep(Duration::from_millis(10));
    }
    let err = grasp_engine::run(&plan(&path), &quiet())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("is locked by another grasp run (pid "),
        "{err}"
    );
    assert!(c.wait().unwrap().success());
    grasp_engine::run(&plan(&path), &quiet()).unwrap();
}

#[test]
fn shards_from_several_processes_merge_into_the_unsharded_result() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = "workspace: ws\nstages:\n  gen: { kind: count, params: { rows: 101, batches: 4, label: s } }\n  after: { kind: concat, inputs: [gen] }\n";
    let path = write_pipeline(dir.path(), yaml);
    // Shards 0 and 2 of 3 in two concurrent processes; shard 1 is left for the merging run.
    let children: Vec<_> = ["0/3", "2/3"]
        .iter()
        .map(|s| child(&path, Some(s)).spawn().unwrap())
        .collect();
    for c in children {
        let out = c.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let p = plan(&path);
    assert!(
        p.workspace.read_manifest("gen").unwrap().is_none(),
        "a shard run does not commit"
    );
    let s = grasp_engine::run(&p, &quiet()).unwrap();
    assert_eq!(
        outcomes(&s),
        [("gen".into(), "done"), ("after".into(), "done")]
    );
    let expected: Vec<String> = (0..101).map(|i| format!("s{i:06}")).collect();
    assert_eq!(rows_of(&p, "gen"), expected);
    assert_eq!(rows_of(&p, "after"), expected);
    let m = p.workspace.read_manifest("gen").unwrap().unwrap();
    let parts = grasp_io::list_parts(&p.workspace.table_dir("gen", &m, "splits")).unwrap();
    assert_eq!(parts.len(), 3, "one part per shard: {parts:?}");
    assert!(!p.workspace.output_dir("gen").join("shards").exists());
}
