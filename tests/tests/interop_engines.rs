//! The report's heatmap query (`sql/heatmap.sql`) gives the same result in Spark and `DuckDB` as
//! in `grasp sql`, over the same workspace: a real pipeline (fixture `grasps` and
//! `predictions` stages, two real `evaluate` stages) is run through the engine, the query runs
//! in DataFusion as `grasp sql` runs it, and `tests/interop/engines.py` runs it in `PySpark`
//! (`local[2]`) and `DuckDB`, reading the workspace's Parquet folders straight from the
//! filesystem layout (`stages/<output>/MANIFEST.json` → `<version>/matches/part-*.parquet`).
//!
//! The query calls none of grasp's UDFs (the IoU and angle difference are columns the
//! `evaluate` stage computed), so the other engines run the query file itself, with three
//! dialect substitutions made by the script (VALUES column names, `make_array`,
//! `array_element`; see its docstring).
//!
//! Python: `$GRASP_PYTHON`, else `python3`, with `python3 -m pip install pyspark duckdb`, and
//! Java 17+ for Spark. Without them the test prints a notice and passes, except under CI (`$CI`
//! set), where it fails. Spark makes it slow: 17 s on an idle 2-core machine (Spark's start-up
//! 7 s, its query 9 s; `DuckDB` 0.1 s), up to 40 s while a build runs beside it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use arrow::array::{Array, Float64Array};
use arrow::record_batch::RecordBatch;
use grasp_engine::{Plan, Registry, RunOptions, StageContext, StageError, StageKind};
use grasp_eval::EvaluateStage;
use grasp_schema::{GraspRecord, PredictionRecord, Table};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The script's exit status when pyspark, duckdb or Java is missing.
const MISSING_MODULES: i32 = 3;
/// The script's exit status when an engine disagrees (it still prints its summary).
const DISAGREE: i32 = 1;

const INSTALL: &str = "python3 -m pip install pyspark duckdb (and Java 17+)";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("interop/engines.py")
}

fn python() -> String {
    std::env::var("GRASP_PYTHON").unwrap_or_else(|_| "python3".to_owned())
}

/// A deterministic number in [0, 1) from a key (splitmix64).
fn unit(key: u64) -> f64 {
    let mut z = key.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

const SCENES: u64 = 30;

fn scene_id(k: u64) -> String {
    format!("scene-{k:02}")
}

/// Scene k has k % 4 positive rectangles and one negative; k % 4 == 0 has only the negative,
/// so it has no ground truth and is counted in `n_no_positive`.
fn fixture_grasps() -> Vec<GraspRecord> {
    let mut out = Vec::new();
    for k in 0..SCENES {
        for i in 0..=(k % 4) as u32 {
            out.push(GraspRecord {
                scene_id: scene_id(k),
                grasp_index: i,
                x_px: 100.0 + 3.0 * k as f64 + 4.0 * f64::from(i),
                y_px: 110.0 - 2.0 * f64::from(i),
                width_px: 60.0 + f64::from(i),
                jaw_px: 20.0,
                theta_rad: (-60.0 + 37.0 * f64::from(i) + k as f64).to_radians(),
                success: i > 0,
                label_source: "dataset".into(),
                score: None,
                trial: None,
            });
        }
    }
    out
}

#[derive(Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct NoParams {}

struct Labels;
impl StageKind for Labels {
    type Params = NoParams;
    const KIND: &'static str = "labels";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::GRASPS)];
    fn reads(&self, _: &NoParams) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: fixture grasps"
    }
    fn run(&self, _: &NoParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut w = ctx.writer(Table::Grasps)?;
        w.write_records(&fixture_grasps())?;
        w.finish()?;
        Ok(())
    }
}

#[derive(Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct ModelParams {
    run_id: String,
    seed: u64,
    /// Also predict a `holdout` subset of only the scenes without ground truth (its
    /// accuracy is NULL).
    #[serde(default)]
    holdout: bool,
}

/// Predictions near one ground-truth rectangle of each scene, scattered in place, size and
/// angle, for two checkpoints; subsets `val` and `test` (and `holdout`).
fn fixture_predictions(p: &ModelParams) -> Vec<PredictionRecord> {
    let mut out = Vec::new();
    for (checkpoint, epoch) in [("first", 0), ("last", 9)] {
        for k in 0..SCENES {
            let key = |d: u64| (p.seed << 32) ^ (u64::from(epoch) << 24) ^ (k << 8) ^ d;
            let subset = if p.holdout && k % 4 == 0 {
                "holdout"
            } else if k % 3 == 0 {
                "test"
            } else {
                "val"
            };
            // Better at the last checkpoint.
            let spread = if epoch == 0 { 1.0 } else { 0.5 };
            out.push(PredictionRecord {
                run_id: p.run_id.clone(),
                phase: "full".into(),
                epoch,
                checkpoint: checkpoint.into(),
                subset: subset.into(),
                scene_id: scene_id(k),
                x_px: 104.0 + 3.0 * k as f64 + spread * 40.0 * (unit(key(1)) - 0.5),
                y_px: 108.0 + spread * 20.0 * (unit(key(2)) - 0.5),
                width_px: 50.0 + 20.0 * unit(key(3)),
                jaw_px: 15.0 + 10.0 * unit(key(4)),
                theta_rad: (-23.0 + k as f64 + spread * 110.0 * (unit(key(5)) - 0.5)).to_radians(),
                score: Some(unit(key(6))),
            });
        }
    }
    out
}

struct Model;
impl StageKind for Model {
    type Params = ModelParams;
    const KIND: &'static str = "model";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::PREDICTIONS)];
    fn reads(&self, _: &ModelParams) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: fixture predictions"
    }
    fn run(&self, params: &ModelParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut w = ctx.writer(Table::Predictions)?;
        w.write_records(&fixture_predictions(params))?;
        w.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Labels).register(Model).register(EvaluateStage);
    r
}

/// Runs the fixture pipeline: two models, each evaluated by its own `evaluate` stage, so the
/// `matches` table is the union of two outputs.
fn run_pipeline(dir: &Path) -> Plan {
    let yaml = "workspace: ws\n\
        stages:\n  \
          labels: { kind: labels }\n  \
          model_a: { kind: model, params: { run_id: run-a, seed: 1 } }\n  \
          model_b: { kind: model, params: { run_id: run-b, seed: 2, holdout: true } }\n  \
          evaluate_a: { kind: evaluate, inputs: [model_a, labels] }\n  \
          evaluate_b: { kind: evaluate, inputs: [model_b, labels] }\n";
    let path = dir.join("pipeline.yaml");
    std::fs::write(&path, yaml).unwrap();
    let plan = Plan::load(&path, &registry()).unwrap();
    grasp_engine::run(
        &plan,
        &RunOptions {
            quiet: true,
            ..RunOptions::default()
        },
    )
    .unwrap();
    plan
}

/// `grasp sql QUERY --format csv` and `--format json` over the workspace: the same session,
/// registration and writers as `pipeline/cli/src/commands/sql.rs` (the binary is not built for
/// this crate's tests).
fn grasp_sql(workspace: &grasp_io::Workspace, sql: &str) -> (Vec<RecordBatch>, Vec<u8>, Vec<u8>) {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let batches = rt.block_on(async {
        let ctx = grasp_sql::session();
        grasp_sql::register_workspace(&ctx, workspace, &registry().tables())
            .await
            .unwrap();
        grasp_sql::query(&ctx, sql).await.unwrap()
    });
    let mut csv = Vec::new();
    let mut w = arrow::csv::WriterBuilder::new()
        .with_header(true)
        .build(&mut csv);
    for b in &batches {
        w.write(b).unwrap();
    }
    drop(w);
    let mut json = Vec::new();
    let mut w = arrow::json::LineDelimitedWriter::new(&mut json);
    for b in &batches {
        w.write(b).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    (batches, csv, json)
}

/// Runs the script; `None` when Python, its modules or Java are missing and that is allowed
/// here.
fn run_script(workspace: &Path, query: &Path, outputs: &[PathBuf]) -> Option<Value> {
    let python = python();
    let missing = |why: String| -> Option<Value> {
        assert!(
            std::env::var_os("CI").is_none(),
            "interop_engines: {why}. Under CI this test must run: `{INSTALL}` (or set GRASP_PYTHON to a Python that has them)"
        );
        eprintln!("interop_engines: SKIPPED: {why}; to run it: {INSTALL}");
        None
    };
    let output = match Command::new(&python)
        .arg(script())
        .arg(workspace)
        .args(outputs)
        .arg("--query")
        .arg(query)
        .output()
    {
        Ok(output) => output,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return missing(format!("no Python interpreter `{python}`"));
        }
        Err(e) => panic!("running {python}: {e}"),
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    let code = output.status.code();
    if code == Some(MISSING_MODULES) {
        return missing(format!(
            "{python} lacks a module or Java: {}",
            stderr.trim()
        ));
    }
    assert!(
        output.status.success() || code == Some(DISAGREE),
        "{python} {} failed ({}):\n{stderr}",
        script().display(),
        output.status
    );
    let summary: Value = serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "the script's output is not JSON ({e}):\n{}\n{stderr}",
            String::from_utf8_lossy(&output.stdout)
        )
    });
    assert!(
        output.status.success(),
        "an engine disagrees with grasp sql:\n{summary:#}"
    );
    Some(summary)
}

#[test]
fn spark_and_duckdb_agree_with_grasp_sql_on_the_heatmap() {
    let dir = tempfile::tempdir().unwrap();
    let plan = run_pipeline(dir.path());
    let ws = &plan.workspace;

    let query = repo().join("sql/heatmap.sql");
    let sql = std::fs::read_to_string(&query).unwrap();
    assert_eq!(sql, grasp_eval::queries::HEATMAP.sql, "the report's query");
    let (batches, csv, json) = grasp_sql(ws, &sql);

    // The fixture is not trivial: 2 runs × 2 checkpoints × subsets (run-b's `holdout` has no
    // ground truth), 100 cells each, accuracies strictly between 0 and 1 and one NULL group.
    let rows: usize = batches.iter().map(RecordBatch::num_rows).sum();
    let groups = 2 * 2 + 2 * 3;
    assert_eq!(rows, groups * 100);
    let accuracy: Vec<Option<f64>> = batches
        .iter()
        .flat_map(|b| {
            let a = b
                .column_by_name("accuracy")
                .unwrap()
                .as_any()
                .downcast_ref::<Float64Array>()
                .unwrap()
                .clone();
            (0..a.len())
                .map(|i| a.is_valid(i).then(|| a.value(i)))
                .collect::<Vec<_>>()
        })
        .collect();
    let nulls = accuracy.iter().filter(|a| a.is_none()).count();
    assert_eq!(nulls, 2 * 100, "run-b's holdout subset, both checkpoints");
    let mut distinct: BTreeMap<u64, f64> = BTreeMap::new();
    for a in accuracy.iter().flatten() {
        distinct.insert(a.to_bits(), *a);
    }
    let inner = distinct.values().filter(|&&a| a > 0.0 && a < 1.0).count();
    assert!(inner >= 10, "{distinct:?}");
    assert!(
        distinct.values().any(|a| (a * 1024.0).fract() != 0.0),
        "some accuracies are not dyadic: {distinct:?}"
    );

    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let outputs = [out.join("heatmap.csv"), out.join("heatmap.json")];
    std::fs::write(&outputs[0], &csv).unwrap();
    std::fs::write(&outputs[1], &json).unwrap();

    let started = Instant::now();
    let Some(summary) = run_script(ws.root(), &query, &outputs) else {
        return;
    };
    let seconds = started.elapsed().as_secs_f64();

    assert_eq!(summary["agree"], true, "{summary:#}");
    assert_eq!(
        summary["tables"]["matches"]["outputs"],
        serde_json::json!(["evaluate_a", "evaluate_b"]),
        "{summary:#}"
    );
    for path in &outputs {
        let g = &summary["grasp"][path.display().to_string()];
        assert_eq!(g["rows"], rows, "{summary:#}");
    }
    assert_eq!(
        summary["grasp"][outputs[0].display().to_string()]["format"],
        "csv"
    );
    assert_eq!(
        summary["grasp"][outputs[1].display().to_string()]["format"],
        "json"
    );
    let spark = &summary["engines"]["spark"];
    assert_eq!(spark["master"], "local[2]", "{summary:#}");
    for engine in ["spark", "duckdb"] {
        let e = &summary["engines"][engine];
        let subs: Vec<u64> = e["substitutions"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(subs, [2, 1, 1], "{engine}: {summary:#}");
        for path in &outputs {
            let c = &e["against"][path.display().to_string()];
            assert_eq!(
                c["agree"],
                true,
                "{engine} vs {}: {summary:#}",
                path.display()
            );
            assert_eq!(c["rows"], rows, "{engine}: {summary:#}");
            assert_eq!(c["mismatches"], 0, "{engine}: {summary:#}");
            // t_iou on every row, accuracy where it is not NULL.
            let f = &c["float_cells"];
            let cells = f["exact"].as_u64().unwrap() + f["within_tolerance"].as_u64().unwrap();
            assert_eq!(cells as usize, 2 * rows - nulls, "{engine}: {f}");
            eprintln!(
                "interop_engines: {engine} {} vs {}: {rows} rows, float cells {f}",
                e["version"],
                path.file_name().unwrap().to_string_lossy()
            );
        }
    }
    eprintln!(
        "interop_engines: the script took {seconds:.1} s (Spark {} s, of which the query {} s; DuckDB {} s)",
        spark["seconds"], spark["query_s"], summary["engines"]["duckdb"]["seconds"]
    );
}
