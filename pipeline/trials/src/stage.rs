//! The `label` and `execute` stage kinds.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use grasp_engine::{InputOutput, StageContext, StageError, StageKind};
use grasp_schema::{GraspRecord, PredictionRecord, Table};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::catalog::SceneCatalog;
use crate::execute::{EXECUTIONS, execute};
use crate::gripper::{Gripper, GripperDrive, GripperModel, GripperSpec};
use crate::label::{ImageGrasp, Sampling, label_scene};
use crate::record::{RecordSpec, record_trial};
use crate::trial::{Protocol, TrialWorld};
use grasp_sim::objects_table::{OBJECTS, input_objects};
use grasp_sim::recipe::{SCENE_RECIPE, has_recipe};

fn boxed(e: impl std::error::Error + Send + Sync + 'static) -> StageError {
    StageError::Other(Box::new(e))
}

/// A grasp to execute in manual mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ManualGrasp {
    /// Only on this scene index (default: every scene).
    #[serde(default)]
    pub scene_index: Option<u64>,
    /// Column, pixels.
    pub x_px: f64,
    /// Row, pixels.
    pub y_px: f64,
    /// Opening axis angle, radians, counter-clockwise on screen (default 0).
    #[serde(default)]
    pub theta_rad: f64,
    /// Opening, m (default 0.085).
    #[serde(default = "d_open")]
    pub opening_m: f64,
}

fn d_open() -> f64 {
    0.085
}

/// Which trials to record as PNG frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordTrials {
    /// Scene indices to record (default [0]).
    #[serde(default = "d_scenes")]
    pub scenes: Vec<u64>,
    /// Trial numbers within each scene (default [0]).
    #[serde(default = "d_trials")]
    pub trials: Vec<u32>,
    /// Camera and frame rate.
    #[serde(default)]
    pub camera: RecordSpec,
}

fn d_scenes() -> Vec<u64> {
    vec![0]
}
fn d_trials() -> Vec<u32> {
    vec![0]
}

/// Params of a `label` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LabelParams {
    /// Random grasps: trials per scene, opening range, pixel σ, θ range (defaults: the
    /// reference's).
    #[serde(default)]
    pub sampling: Sampling,
    /// The attempt's phases and success test (defaults: the reference's).
    #[serde(default)]
    pub protocol: Protocol,
    /// `reference` (default: the anchor's two-box gripper), `{urdf: path}` (e.g. the
    /// Robotiq 2F-85) or `{custom: {…}}`.
    #[serde(default)]
    pub gripper: GripperSpec,
    /// How the gripper is simulated: `articulated` (default: a URDF's own links, joints and
    /// collision meshes; a gripper given by dimensions is its two pads) or `pads` (two box
    /// pads with the URDF's dimensions mapped, the model of tables labelled before it).
    #[serde(default)]
    pub gripper_model: GripperModel,
    /// Pad friction and finger motor limits (defaults: the reference's).
    #[serde(default)]
    pub drive: GripperDrive,
    /// Seed of the grasp draws: trial t of scene s draws from (seed, `scene_id`, t) alone
    /// (default 0).
    #[serde(default)]
    pub seed: u64,
    /// Manual mode: run these grasps instead of random ones (default: none, random).
    #[serde(default)]
    pub manual: Option<Vec<ManualGrasp>>,
    /// Debug recording of some trials as PNG frames under `debug/` (default: none).
    #[serde(default)]
    pub record: Option<RecordTrials>,
    /// Worker threads (default 0: all cores). The output does not depend on it.
    #[serde(default)]
    pub threads: usize,
}

impl Default for LabelParams {
    fn default() -> Self {
        serde_json::from_str("{}").expect("every field has a default")
    }
}

/// The `simulate` input (the first with a scene recipe) and the object models the trial
/// stages need (from their `objects` inputs).
fn catalog(
    ctx: &StageContext,
) -> Result<(SceneCatalog, &InputOutput, HashSet<String>), StageError> {
    let sim = ctx
        .inputs
        .iter()
        .find(|i| has_recipe(&i.manifest))
        .ok_or_else(|| {
            StageError::msg(format!(
                "no input has a scene recipe (`{SCENE_RECIPE}`, written by a simulate stage)"
            ))
        })?;
    let objects: Vec<_> = input_objects(&ctx.inputs)
        .map_err(boxed)?
        .into_iter()
        .map(|(m, _)| m)
        .collect();
    let cat = SceneCatalog::from_input(sim, &objects, &ctx.base_dir).map_err(boxed)?;
    // Every scene the simulate stage wrote must be regenerable: an id the catalog does not
    // know means the object models differ from the ones the simulate stage used (e.g. its
    // objects input was not found and the default tube stood in), so fail loudly instead of
    // skipping scenes.
    let present = match sim.table_dir(Table::Scenes.name()) {
        Some(dir) => scene_ids(&dir)?,
        None => HashSet::new(),
    };
    {
        let mut missing: Vec<&String> = present
            .iter()
            .filter(|id| cat.index_of(id).is_none())
            .collect();
        if !missing.is_empty() {
            missing.sort();
            let objects: Vec<&str> = cat.objects.iter().map(|o| o.object_id.as_str()).collect();
            return Err(StageError::msg(format!(
                "{} of the {} scenes of `{}` cannot be regenerated from its scene recipe with the \
                 objects [{}] (first: {})",
                missing.len(),
                present.len(),
                sim.stage,
                objects.join(", "),
                missing[0]
            )));
        }
    }
    Ok((cat, sim, present))
}

/// Labels simulated scenes by Monte-Carlo grasp trials.
#[derive(Debug, Default)]
pub struct LabelStage;

struct SceneResult {
    /// Whether the scene was regenerated and its trials ran.
    labelled: bool,
    grasps: Vec<GraspRecord>,
    error: Option<String>,
}

impl StageKind for LabelStage {
    type Params = LabelParams;
    const KIND: &'static str = "label";
    /// 2: `grasps.trial.simulated_to`. 3: trials start with the settled objects asleep;
    /// rolling friction for every contact pair.
    const VERSION: u32 = 4;
    /// Grasps only: the scenes are the `simulate` stage's, read from it (no stage republishes
    /// another's table).
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::GRASPS)];

    /// The scenes of a `simulate` input (it regenerates them), object models when an input
    /// has them.
    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
            .required(Table::Scenes.name())
            .required(SCENE_RECIPE)
            .optional(OBJECTS.name)
    }

    fn describe(&self) -> &'static str {
        "label simulated scenes by grasp trials (floating gripper, two pads or the URDF's linkage; the reference's Monte-Carlo protocol); writes grasps (label_source sim_trial); the scenes stay the simulate stage's"
    }

    fn shardable(&self) -> bool {
        true
    }

    fn validate(&self, p: &LabelParams, _inputs: &BTreeMap<String, String>) -> Result<(), String> {
        p.sampling.validate()?;
        p.protocol.validate()?;
        if let GripperSpec::Custom(g) = &p.gripper {
            g.validate()?;
        }
        if p.manual.as_ref().is_some_and(Vec::is_empty) {
            return Err("manual: an empty list; leave it out for random trials".into());
        }
        Ok(())
    }

    fn source_paths(&self, p: &LabelParams, base_dir: &Path) -> Vec<PathBuf> {
        match &p.gripper {
            GripperSpec::Urdf(path) => vec![base_dir.join(path)],
            _ => Vec::new(),
        }
    }

    fn run(&self, p: &LabelParams, ctx: &StageContext) -> Result<(), StageError> {
        let gripper = p
            .gripper
            .build(&ctx.base_dir, p.gripper_model)
            .map_err(boxed)?;
        let geometry = gripper.geometry;
        let (cat, sim, present) = catalog(ctx)?;
        let indices: Vec<u64> = (0..cat.len())
            .filter(|i| ctx.shard.is_none_or(|s| s.owns(*i as usize)))
            .collect();
        ctx.info(format!(
            "{} scenes of `{}`, {} trials each ({}), gripper opening {:.1} mm ({})",
            indices.len(),
            sim.stage,
            p.manual
                .as_ref()
                .map_or(p.sampling.trials_per_scene as usize, Vec::len),
            if p.manual.is_some() {
                "manual"
            } else {
                match p.sampling.sampler {
                    crate::label::SamplerKind::Reference => "reference sampler",
                    crate::label::SamplerKind::Antipodal => "antipodal sampler",
                    crate::label::SamplerKind::Mixed => "mixed sampler",
                }
            },
            geometry.max_opening_m * 1e3,
            gripper.model().as_str()
        ));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(p.threads)
            .build()
            .map_err(|e| StageError::msg(format!("thread pool: {e}")))?;
        let bar = ctx.progress(indices.len() as u64, "scenes");
        let mut grasps_w = ctx.writer(Table::Grasps)?;
        let (mut trials, mut successes, mut scenes_done) = (0usize, 0usize, 0usize);
        let chunk = (pool.current_num_threads() * 4).max(8);
        for part in indices.chunks(chunk) {
            let results: Vec<SceneResult> = pool.install(|| {
                part.par_iter()
                    .map(|&i| {
                        let r = label_one(p, &cat, &present, &gripper, i, ctx);
                        bar.inc(1);
                        r
                    })
                    .collect()
            });
            for r in results {
                if let Some(e) = r.error {
                    ctx.warn(e);
                }
                if r.labelled {
                    scenes_done += 1;
                }
                trials += r.grasps.len();
                successes += r.grasps.iter().filter(|g| g.success).count();
                grasps_w.write_records(&r.grasps)?;
            }
        }
        bar.finish_and_clear();
        grasps_w.finish()?;
        ctx.info(format!(
            "labelled {scenes_done} scenes: {trials} trials, {successes} successes ({:.1}%)",
            100.0 * successes as f64 / trials.max(1) as f64
        ));
        Ok(())
    }
}

fn scene_ids(dir: &Path) -> Result<HashSet<String>, StageError> {
    use arrow::array::{Array, StringArray};
    let mut out = HashSet::new();
    for batch in grasp_io::TableReader::open(dir, Table::Scenes, 256)? {
        let batch = batch?;
        let col = batch
            .column_by_name("scene_id")
            .and_then(|c| c.as_any().downcast_ref::<StringArray>().cloned())
            .ok_or_else(|| StageError::msg(format!("{}: no scene_id column", dir.display())))?;
        for k in 0..col.len() {
            out.insert(col.value(k).to_owned());
        }
    }
    Ok(out)
}

fn label_one(
    p: &LabelParams,
    cat: &SceneCatalog,
    present: &HashSet<String>,
    gripper: &Gripper,
    index: u64,
    ctx: &StageContext,
) -> SceneResult {
    let geometry = gripper.geometry;
    // A scene that fails to regenerate failed in the simulate stage too (same draws).
    let Ok(scene) = cat.scene(index) else {
        return SceneResult {
            labelled: false,
            grasps: Vec::new(),
            error: None,
        };
    };
    if !present.contains(&scene.scene_id) {
        return SceneResult {
            labelled: false,
            grasps: Vec::new(),
            error: Some(format!(
                "scene {index} ({}) regenerated but is not in the simulate output; skipped",
                scene.scene_id
            )),
        };
    }
    let tw = TrialWorld::new(&scene.snapshot, gripper, p.drive);
    let manual: Option<Vec<ImageGrasp>> = p.manual.as_ref().map(|m| {
        m.iter()
            .filter(|g| g.scene_index.is_none_or(|s| s == index))
            .map(|g| ImageGrasp {
                x_px: g.x_px,
                y_px: g.y_px,
                theta_rad: g.theta_rad,
                opening_m: g.opening_m,
            })
            .collect()
    });
    let trials = label_scene(
        &scene,
        &tw,
        &p.sampling,
        &p.protocol,
        p.seed,
        manual.as_deref(),
    );
    let mut error = None;
    if let Some(rec) = &p.record
        && rec.scenes.contains(&index)
    {
        for &t in &rec.trials {
            let Some(lt) = trials.get(t as usize) else {
                continue;
            };
            let dir = ctx
                .out_dir
                .join(format!("debug/scene_{index:06}/trial_{t:03}"));
            if let Err(e) = record_trial(&scene, &tw, &lt.command, &p.protocol, &rec.camera, &dir) {
                error = Some(e.to_string());
            }
        }
    }
    let grasps = trials
        .iter()
        .enumerate()
        .map(|(k, t)| t.record(&scene.scene_id, k as u32, &scene.camera, &geometry))
        .collect();
    SceneResult {
        labelled: true,
        grasps,
        error,
    }
}

// ---------------------------------------------------------------------------------------------
// execute

/// Params of an `execute` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExecuteParams {
    /// The attempt's phases and success test (defaults: the reference's).
    #[serde(default)]
    pub protocol: Protocol,
    /// Gripper (default `reference`).
    #[serde(default)]
    pub gripper: GripperSpec,
    /// `articulated` (default) or `pads`, as for `label`.
    #[serde(default)]
    pub gripper_model: GripperModel,
    #[serde(default)]
    pub drive: GripperDrive,
    /// Only predictions of this subset, e.g. `test` (default: all).
    #[serde(default)]
    pub subset: Option<String>,
    /// Only predictions of this epoch (default: all).
    #[serde(default)]
    pub epoch: Option<u32>,
    /// Only predictions of this checkpoint: `first`, `middle`, `last`, `best` (the names the
    /// `train` stage writes), or `all` for every checkpoint. A `train` stage predicts each
    /// scene once per checkpoint, so without this filter a scene would be grasped several
    /// times. Default (`null`): `best` when the (subset- and epoch-filtered) predictions
    /// have it, otherwise every checkpoint (e.g. a predictions table of one checkpoint only).
    #[serde(default)]
    pub checkpoint: Option<String>,
    /// Worker threads (default 0: all cores).
    #[serde(default)]
    pub threads: usize,
}

impl Default for ExecuteParams {
    fn default() -> Self {
        serde_json::from_str("{}").expect("every field has a default")
    }
}

/// The checkpoint that `execute` selects when none is named.
pub const DEFAULT_CHECKPOINT: &str = "best";

/// Keeps the predictions of checkpoint `wanted` (`Some("all")`: every one; `None`:
/// [`DEFAULT_CHECKPOINT`] when present, otherwise every one). Returns them, in order, and a
/// description of the choice for the log.
pub fn select_checkpoint(
    preds: Vec<PredictionRecord>,
    wanted: Option<&str>,
) -> (Vec<PredictionRecord>, String) {
    let name = match wanted {
        Some("all") => return (preds, "all (as asked)".into()),
        Some(c) => c.to_owned(),
        None if preds.iter().any(|r| r.checkpoint == DEFAULT_CHECKPOINT) => {
            DEFAULT_CHECKPOINT.to_owned()
        }
        None => return (preds, format!("all (no `{DEFAULT_CHECKPOINT}` among them)")),
    };
    let kept = preds.into_iter().filter(|r| r.checkpoint == name).collect();
    (kept, format!("`{name}`"))
}

/// Runs predicted rectangles as grasp trials (closed-loop evaluation).
#[derive(Debug, Default)]
pub struct ExecuteStage;

impl StageKind for ExecuteStage {
    type Params = ExecuteParams;
    const KIND: &'static str = "execute";
    /// 2: `executions.simulated_to`. 3: as `label`'s 3.
    const VERSION: u32 = 4;
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(crate::execute::EXECUTIONS)];

    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
            .required(Table::Predictions.name())
            .required(Table::Scenes.name())
            .required(SCENE_RECIPE)
            .optional(OBJECTS.name)
    }

    fn describe(&self) -> &'static str {
        "execute predicted grasp rectangles as simulated trials on their scenes; writes an executions table (success, lift, contacts)"
    }

    fn shardable(&self) -> bool {
        true
    }

    fn validate(
        &self,
        p: &ExecuteParams,
        _inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        p.protocol.validate()?;
        if let GripperSpec::Custom(g) = &p.gripper {
            g.validate()?;
        }
        Ok(())
    }

    fn source_paths(&self, p: &ExecuteParams, base_dir: &Path) -> Vec<PathBuf> {
        match &p.gripper {
            GripperSpec::Urdf(path) => vec![base_dir.join(path)],
            _ => Vec::new(),
        }
    }

    fn run(&self, p: &ExecuteParams, ctx: &StageContext) -> Result<(), StageError> {
        let gripper = p
            .gripper
            .build(&ctx.base_dir, p.gripper_model)
            .map_err(boxed)?;
        let (cat, _, _) = catalog(ctx)?;
        let mut preds: Vec<PredictionRecord> = Vec::new();
        for dir in ctx.input_tables(Table::Predictions) {
            preds.extend(grasp_io::read_records::<PredictionRecord>(&dir)?);
        }
        if preds.is_empty() {
            return Err(StageError::msg(
                "no input has a non-empty predictions table",
            ));
        }
        let preds: Vec<PredictionRecord> = preds
            .into_iter()
            .filter(|r| p.subset.as_ref().is_none_or(|s| &r.subset == s))
            .filter(|r| p.epoch.is_none_or(|e| r.epoch == e))
            .collect();
        let (preds, chosen) = select_checkpoint(preds, p.checkpoint.as_deref());
        ctx.info(format!(
            "{} predictions of checkpoint {chosen}",
            preds.len()
        ));
        if preds.is_empty() {
            return Err(StageError::msg(format!(
                "no prediction left after the filters (subset {:?}, epoch {:?}, checkpoint {chosen})",
                p.subset, p.epoch
            )));
        }
        let preds: Vec<PredictionRecord> = preds
            .into_iter()
            .enumerate()
            .filter(|(k, _)| ctx.shard.is_none_or(|s| s.owns(*k)))
            .map(|(_, r)| r)
            .collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(p.threads)
            .build()
            .map_err(|e| StageError::msg(format!("thread pool: {e}")))?;
        let rows = pool.install(|| execute(&preds, &cat, &gripper, p.drive, &p.protocol));
        let mut writer = ctx.writer(EXECUTIONS)?;
        writer.write_rows(&rows)?;
        writer.finish()?;
        let run = rows.iter().filter(|r| r.executed).count();
        let ok = rows.iter().filter(|r| r.success).count();
        ctx.info(format!(
            "executed {run} of {} predictions: {ok} successes ({:.1}% of executed)",
            rows.len(),
            100.0 * ok as f64 / run.max(1) as f64
        ));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pred(scene: &str, epoch: u32, checkpoint: &str) -> PredictionRecord {
        PredictionRecord {
            run_id: "r".into(),
            phase: "p".into(),
            epoch,
            checkpoint: checkpoint.into(),
            subset: "val".into(),
            scene_id: scene.into(),
            x_px: 1.0,
            y_px: 2.0,
            width_px: 3.0,
            jaw_px: 4.0,
            theta_rad: 0.0,
            score: None,
        }
    }

    fn train_like() -> Vec<PredictionRecord> {
        let mut v = Vec::new();
        for s in ["a", "b"] {
            v.push(pred(s, 0, "first"));
            v.push(pred(s, 1, "middle"));
            v.push(pred(s, 2, "best"));
            v.push(pred(s, 2, "last"));
        }
        v
    }

    #[test]
    fn the_default_executes_the_best_checkpoint_once_per_scene() {
        let (kept, _) = select_checkpoint(train_like(), None);
        let scenes: Vec<&str> = kept.iter().map(|r| r.scene_id.as_str()).collect();
        assert_eq!(scenes, ["a", "b"]);
        assert!(kept.iter().all(|r| r.checkpoint == "best"));
        let (kept, _) = select_checkpoint(train_like(), Some("last"));
        assert_eq!(kept.len(), 2);
        assert!(kept.iter().all(|r| r.checkpoint == "last"));
        assert_eq!(select_checkpoint(train_like(), Some("all")).0.len(), 8);
        assert!(select_checkpoint(train_like(), Some("nope")).0.is_empty());
        // Without a `best` checkpoint the default keeps every prediction.
        let one = vec![pred("a", 0, "c"), pred("b", 0, "c")];
        assert_eq!(select_checkpoint(one, None).0.len(), 2);
        assert_eq!(ExecuteParams::default().checkpoint, None);
    }
}
