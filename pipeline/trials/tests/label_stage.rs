//! The `label` and `execute` kinds in an engine pipeline: determinism across thread counts,
//! scenes passed through unchanged, manual mode with a debug recording, closed-loop execution.

use std::collections::BTreeMap;
use std::path::Path;

use grasp_engine::{Plan, Registry, RunOptions, StageContext, StageError, StageKind, StageOutcome};
use grasp_schema::{GraspRecord, PredictionRecord, SceneRecord, Table};
use grasp_sim::stage::SimulateStage;
use grasp_trials::execute::read_executions;
use grasp_trials::stage::{ExecuteStage, LabelStage};

/// A stand-in for `train`: one prediction per scene, the first labelled grasp.
#[derive(Debug, Default)]
struct FakePredict;

impl StageKind for FakePredict {
    type Params = serde_json::Value;
    const KIND: &'static str = "fake_predict";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::PREDICTIONS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new().required(Table::Grasps.name())
    }
    fn describe(&self) -> &'static str {
        "test: predictions from labels"
    }
    fn run(&self, _p: &serde_json::Value, ctx: &StageContext) -> Result<(), StageError> {
        let mut rows = Vec::new();
        for dir in ctx.input_tables(Table::Grasps) {
            for g in grasp_io::read_records::<GraspRecord>(&dir)? {
                if g.grasp_index == 0 {
                    rows.push(PredictionRecord {
                        run_id: "r".into(),
                        phase: "p".into(),
                        epoch: 0,
                        checkpoint: "c".into(),
                        subset: "test".into(),
                        scene_id: g.scene_id,
                        x_px: g.x_px,
                        y_px: g.y_px,
                        width_px: g.width_px,
                        jaw_px: g.jaw_px,
                        theta_rad: g.theta_rad,
                        score: None,
                    });
                }
            }
        }
        let mut w = ctx.writer(Table::Predictions)?;
        w.write_records(&rows)?;
        w.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut reg = Registry::new();
    reg.register(SimulateStage)
        .register(LabelStage)
        .register(ExecuteStage)
        .register(FakePredict);
    reg
}

const SIM: &str = "  sim:
    kind: simulate
    params:
      scenes: 3
      seed: 5
      ground: { type: plane }
      rocks: null
      settle: { min_steps: 480, max_steps: 480 }
      camera: { intrinsics: { custom: { width_px: 160, height_px: 120, fx: 103.92, fy: 103.92, cx: 79.5, cy: 59.5 } } }
      lighting: { shadow_map_px: 0 }
";

fn run(dir: &Path, stages: &str) -> Plan {
    let path = dir.join("pipeline.yaml");
    std::fs::write(&path, format!("workspace: ws\nstages:\n{SIM}{stages}")).unwrap();
    let plan = Plan::load(&path, &registry()).unwrap();
    let opts = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    let s = grasp_engine::run(&plan, &opts).unwrap();
    assert!(
        s.stages.iter().all(|st| st.outcome == StageOutcome::Done),
        "{:?}",
        s.stages
    );
    plan
}

fn table_bytes(plan: &Plan, stage: &str, table: &str) -> Vec<Vec<u8>> {
    let m = plan.workspace.read_manifest(stage).unwrap().unwrap();
    let dir = plan.workspace.table_dir(stage, &m, table);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    files.iter().map(|f| std::fs::read(f).unwrap()).collect()
}

fn label_yaml(threads: usize) -> String {
    format!(
        "  label:
    kind: label
    inputs: [sim]
    params: {{ sampling: {{ trials_per_scene: 4 }}, seed: 2, threads: {threads} }}
"
    )
}

#[test]
fn label_is_deterministic_across_threads_and_regenerates_the_simulated_scenes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let pa = run(a.path(), &label_yaml(1));
    let pb = run(b.path(), &label_yaml(2));
    assert_eq!(
        table_bytes(&pa, "label", "grasps"),
        table_bytes(&pb, "label", "grasps")
    );
    let m = pa.workspace.read_manifest("label").unwrap().unwrap();
    let grasps: Vec<GraspRecord> =
        grasp_io::read_records(&pa.workspace.table_dir("label", &m, "grasps")).unwrap();
    assert_eq!(grasps.len(), 12);
    for g in &grasps {
        assert_eq!(g.label_source, "sim_trial");
        let t = g.trial.as_ref().unwrap();
        assert!(t.steps > 300 && t.grasp_depth_m > 0.3 && t.grasp_depth_m < 0.41);
        assert!(g.width_px > 0.0 && g.jaw_px > 0.0);
        assert_eq!(
            g.success,
            t.lifted_height_m >= 0.05 && t.contact_left && t.contact_right
        );
    }
    // The scenes stay the simulate stage's (no copy), and the scenes label regenerated to
    // run its trials are those rows exactly.
    assert!(!m.tables.contains_key("scenes"), "{:?}", m.tables);
    let ms = pa.workspace.read_manifest("sim").unwrap().unwrap();
    let sim: Vec<SceneRecord> =
        grasp_io::read_records(&pa.workspace.table_dir("sim", &ms, "scenes")).unwrap();
    let input = grasp_engine::InputOutput {
        stage: "sim".into(),
        kind: "simulate".into(),
        manifest: ms.clone(),
        dir: pa.workspace.output_dir("sim").join(&ms.version),
    };
    let cat = grasp_trials::catalog::SceneCatalog::from_input(&input, &[], &pa.base_dir).unwrap();
    assert_eq!(sim.len(), 3);
    for row in &sim {
        let i = cat.index_of(&row.scene_id).unwrap();
        let again = cat.scene(i).unwrap();
        assert_eq!(&again.record(&cat.object(i).source_path), row);
    }
}

#[test]
fn manual_mode_records_frames_and_execute_runs_predictions() {
    let dir = tempfile::tempdir().unwrap();
    let stages = "  label:
    kind: label
    inputs: [sim]
    params:
      sampling: { trials_per_scene: 3 }
      record: { scenes: [0], trials: [0], camera: { every_steps: 100, size_px: [96, 72] } }
  manual:
    kind: label
    inputs: [sim]
    params:
      manual: [ { scene_index: 1, x_px: 80, y_px: 60, theta_rad: 0.3, opening_m: 0.06 } ]
  predict:
    kind: fake_predict
    inputs: [label]
  execute:
    kind: execute
    inputs: [sim, predict]
";
    let plan = run(dir.path(), stages);
    // The recording: a few PNG frames.
    let m = plan.workspace.read_manifest("label").unwrap().unwrap();
    let rec = plan
        .workspace
        .output_dir("label")
        .join(&m.version)
        .join("debug/scene_000000/trial_000");
    let frames: Vec<_> = std::fs::read_dir(&rec).unwrap().flatten().collect();
    assert!(
        frames.len() >= 4,
        "{} frames in {}",
        frames.len(),
        rec.display()
    );
    // Manual: exactly one trial, on scene 1, at the given pixel.
    let mm = plan.workspace.read_manifest("manual").unwrap().unwrap();
    assert!(!mm.tables.contains_key("scenes"));
    let g: Vec<GraspRecord> =
        grasp_io::read_records(&plan.workspace.table_dir("manual", &mm, "grasps")).unwrap();
    assert_eq!(g.len(), 1);
    assert_eq!((g[0].x_px, g[0].y_px), (80.0, 60.0));
    // Execute: one row per scene, each executed; a label re-run reproduces its outcome.
    let me = plan.workspace.read_manifest("execute").unwrap().unwrap();
    let ex = read_executions(
        &plan
            .workspace
            .output_dir("execute")
            .join(&me.version)
            .join("executions"),
    )
    .unwrap();
    assert_eq!(ex.len(), 3);
    assert!(ex.iter().all(|r| r.executed && r.steps > 300));
    let labels: BTreeMap<String, bool> =
        grasp_io::read_records::<GraspRecord>(&plan.workspace.table_dir("label", &m, "grasps"))
            .unwrap()
            .into_iter()
            .filter(|g| g.grasp_index == 0)
            .map(|g| (g.scene_id, g.success))
            .collect();
    let same = ex
        .iter()
        .filter(|r| labels[&r.scene_id] == r.success)
        .count();
    assert_eq!(
        same, 3,
        "{same} of 3 executions reproduce their label: {ex:?}"
    );
}

fn sample_banana() -> Option<std::path::PathBuf> {
    grasp_io::sample_data::find(
        "ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj",
    )
}

/// Regression: the `objects` stage lists its table under the manifest's `files`, not its
/// `tables`, so the trial stages did not find it and regenerated every scene with the default
/// tube: only the scenes of the first object (`tube_000`) matched and were labelled. Every
/// simulated scene, tubes and meshes, must be labelled; a label stage without the objects
/// stage among its inputs fails, naming the stage to add.
#[test]
fn every_simulated_scene_of_every_object_is_labelled() {
    let dir = tempfile::tempdir().unwrap();
    let banana = sample_banana();
    let meshes = match &banana {
        Some(p) => format!(
            "      meshes: [ {{ path: {}, scale: {{ factor: 1.0 }} }} ]\n",
            p.display()
        ),
        None => String::new(),
    };
    let yaml = format!(
        "workspace: ws
stages:
  objects:
    kind: objects
    params:
      tubes: {{ count: 2 }}
      seed: 7
{meshes}  sim:
    kind: simulate
    inputs: [objects]
    params:
      scenes: 6
      seed: 5
      ground: {{ type: plane }}
      rocks: null
      camera: {{ intrinsics: {{ custom: {{ width_px: 160, height_px: 120, fx: 103.92, fy: 103.92, cx: 79.5, cy: 59.5 }} }} }}
      lighting: {{ shadow_map_px: 0 }}
  label:
    kind: label
    inputs: [sim, objects]
    params: {{ sampling: {{ trials_per_scene: 2 }}, seed: 2 }}
  label_via_sim:
    kind: label
    inputs: [sim]
    params: {{ sampling: {{ trials_per_scene: 2 }}, seed: 2 }}
"
    );
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(&path, yaml).unwrap();
    let mut reg = registry();
    reg.register(grasp_sim::stage::ObjectsStage);
    let plan = Plan::load(&path, &reg).unwrap();
    let opts = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    // `label_via_sim` lacks the objects the scenes were made of: the arrow from `objects` is
    // a table among its inputs or nothing (no stage looks into another's inputs).
    let e = grasp_engine::run(&plan, &opts).unwrap_err().to_string();
    assert_eq!(
        e,
        "stages failed: label_via_sim: the scenes of `sim` use object `tube_000` \
         (tube:length_m=0.12,diameter_m=0.02,wall_m=solid,caps=Both, scale 1) from the objects \
         table of `objects`, but no input of this stage has it in an `objects` table: add \
         `objects` to its inputs"
    );
    let read = |stage: &str, table: &str| {
        let m = plan.workspace.read_manifest(stage).unwrap().unwrap();
        plan.workspace.table_dir(stage, &m, table)
    };
    let sim: Vec<SceneRecord> = grasp_io::read_records(&read("sim", "scenes")).unwrap();
    let mut objects: Vec<&str> = sim.iter().map(|s| s.object_id.as_str()).collect();
    objects.sort_unstable();
    objects.dedup();
    let mut expected = vec!["tube_000", "tube_001"];
    if banana.is_some() {
        expected.insert(0, "YcbBanana");
    }
    assert_eq!(objects, expected, "every object has a simulated scene");
    let mut sim_ids: Vec<&str> = sim.iter().map(|s| s.scene_id.as_str()).collect();
    sim_ids.sort_unstable();
    assert!(
        plan.workspace
            .read_manifest("label_via_sim")
            .unwrap()
            .is_none()
    );
    for stage in ["label"] {
        let grasps: Vec<GraspRecord> = grasp_io::read_records(&read(stage, "grasps")).unwrap();
        let mut ids: Vec<&str> = grasps.iter().map(|g| g.scene_id.as_str()).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids, sim_ids, "{stage}: every simulated scene is labelled");
        for id in &sim_ids {
            let n = grasps.iter().filter(|g| g.scene_id == *id).count();
            assert_eq!(n, 2, "{stage}: scene {id} has its trials");
        }
    }
}

/// `label` and `execute` take what they need from declared outputs only (the simulate stage's
/// scene recipe and tables, no workspace paths): a workspace moved to another folder after
/// `simulate` committed still labels and executes, with the rows of an unmoved run.
#[test]
fn a_moved_workspace_still_labels_and_executes() {
    let stages = format!(
        "{}  predict:
    kind: fake_predict
    inputs: [label]
  execute:
    kind: execute
    inputs: [sim, predict]
",
        label_yaml(1)
    );
    let root = tempfile::tempdir().unwrap();
    let (first, moved) = (root.path().join("first"), root.path().join("moved"));
    std::fs::create_dir_all(&first).unwrap();
    run(&first, "");
    std::fs::rename(&first, &moved).unwrap();
    let path = moved.join("pipeline.yaml");
    std::fs::write(&path, format!("workspace: ws\nstages:\n{SIM}{stages}")).unwrap();
    let plan = Plan::load(&path, &registry()).unwrap();
    let opts = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    let s = grasp_engine::run(&plan, &opts).unwrap();
    let outcome = |name: &str| {
        s.stages
            .iter()
            .find(|st| st.stage == name)
            .map(|st| st.outcome.clone())
            .unwrap()
    };
    // The simulate output moved with the workspace and is still fresh.
    assert_eq!(outcome("sim"), StageOutcome::Skipped);
    for name in ["label", "predict", "execute"] {
        assert_eq!(outcome(name), StageOutcome::Done, "{name}");
    }
    let unmoved = tempfile::tempdir().unwrap();
    let reference = run(unmoved.path(), &stages);
    for (stage, table) in [("label", "grasps"), ("execute", "executions")] {
        assert_eq!(
            table_bytes(&plan, stage, table),
            table_bytes(&reference, stage, table),
            "{stage}"
        );
    }
    let m = plan.workspace.read_manifest("execute").unwrap().unwrap();
    let rows = read_executions(&plan.workspace.table_dir("execute", &m, "executions")).unwrap();
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|r| r.executed), "{rows:?}");
}

/// A label stage whose simulate input used object models it cannot find among its own inputs
/// fails with a message naming the object and the stage to add.
#[test]
fn a_label_stage_without_the_simulate_stages_objects_names_them() {
    let recipe = grasp_sim::recipe::SceneRecipe {
        recipe_version: grasp_sim::recipe::RECIPE_VERSION,
        simulate: grasp_sim::scene::SceneSpec::default(),
        objects: vec![grasp_sim::recipe::ObjectRef {
            object_id: "ycb_banana".into(),
            kind: grasp_sim::objects::ObjectKind::Mesh,
            source_path: "ycb/011_banana/textured.obj".into(),
            scale: 1.0,
            origin: grasp_sim::recipe::ObjectOrigin::ObjectsTable {
                stage: "objects".into(),
            },
        }],
    };
    let e = recipe.resolve_objects("sim", &[]).unwrap_err();
    assert_eq!(
        grasp_schema::error::chain(&e).to_string(),
        "the scenes of `sim` use object `ycb_banana` (ycb/011_banana/textured.obj, scale 1) from \
         the objects table of `objects`, but no input of this stage has it in an `objects` \
         table: add `objects` to its inputs"
    );
}
