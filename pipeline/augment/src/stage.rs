//! The `augment` stage kind.

use std::collections::{BTreeMap, HashMap};
use std::hash::BuildHasher;

use grasp_engine::{StageContext, StageError, StageKind};
use grasp_io::TableReader;
use grasp_schema::{GraspRecord, SceneRecord, Table};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{AugmentConfig, AugmentError, augment_decoded, decode_scene, encode_scene};

/// Params of an `augment` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AugmentParams {
    /// Augmented copies written per input scene. Default 4.
    #[serde(default = "default_copies")]
    pub copies: u32,
    /// Also write every original scene and its grasps, unchanged (same `scene_id`, original
    /// resolution), before its copies. Default false.
    #[serde(default)]
    pub include_originals: bool,
    /// Seed of all sampled parameters; copy `k` of a scene uses
    /// `sample_rng(seed, scene_id, k)`. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Scenes read and augmented (in parallel) per batch. Default 8.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// The distributions of the transform parameters (see `AugmentConfig`). Default: all
    /// defaults (224×224 output, full rotations, zoom 0.8–1.2, ...).
    #[serde(default)]
    pub transform: AugmentConfig,
}

fn default_copies() -> u32 {
    4
}
fn default_batch() -> usize {
    8
}

impl Default for AugmentParams {
    fn default() -> Self {
        AugmentParams {
            copies: default_copies(),
            include_originals: false,
            seed: 0,
            batch_size: default_batch(),
            transform: AugmentConfig::default(),
        }
    }
}

/// Writes augmented copies of the scenes (and their grasps) of its inputs.
///
/// Reads every input's `scenes` table in batches of `batch_size` rows and all inputs'
/// `grasps` (held in memory by `scene_id`, sorted by `grasp_index`), augments each scene's
/// copies in parallel (rayon) and writes new `scenes` / `grasps` tables in input order:
/// per scene, the original (if `include_originals`), then copies `0..copies`. Copy rows get
/// `scene_id` = content id of (original id, copy index, params JSON), `augment_of` = the
/// original's id and `augment_params` = the [`crate::TransformParams`] JSON. Shardable:
/// shard `I/N` takes the scenes whose position in the inputs is `≡ I (mod N)`.
#[derive(Debug, Default)]
pub struct Augment;

/// What [`augment_scenes`] did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct AugmentCounts {
    /// Input scenes augmented.
    pub scenes: u64,
    /// Augmented copies written (originals not counted).
    pub copies: u64,
    /// Rectangles offered to the copies (each scene's count times its copies).
    pub rects_in: u64,
    /// Rectangles kept in the copies.
    pub rects_kept: u64,
    /// Rectangles dropped as they left the output image.
    pub rects_dropped: u64,
}

impl AugmentCounts {
    fn add(&mut self, o: AugmentCounts) {
        self.scenes += o.scenes;
        self.copies += o.copies;
        self.rects_in += o.rects_in;
        self.rects_kept += o.rects_kept;
        self.rects_dropped += o.rects_dropped;
    }
}

type Rows = Vec<(SceneRecord, Vec<GraspRecord>)>;

fn process(
    scene: &SceneRecord,
    grasps: &[GraspRecord],
    params: &AugmentParams,
) -> Result<(Rows, AugmentCounts), AugmentError> {
    let sample = decode_scene(scene, grasps)?;
    let mut rows = Vec::with_capacity(params.copies as usize + 1);
    let mut counts = AugmentCounts {
        scenes: 1,
        ..AugmentCounts::default()
    };
    if params.include_originals {
        rows.push((scene.clone(), grasps.to_vec()));
    }
    for copy in 0..params.copies {
        let aug = augment_decoded(
            &sample,
            &scene.scene_id,
            &params.transform,
            params.seed,
            u64::from(copy),
        );
        counts.copies += 1;
        counts.rects_in += sample.grasps.len() as u64;
        counts.rects_kept += aug.sample.grasps.len() as u64;
        counts.rects_dropped += aug.dropped as u64;
        rows.push(encode_scene(scene, grasps, &aug.sample, &aug.params, copy)?);
    }
    Ok((rows, counts))
}

/// The stage's work on one batch of scenes, in parallel on the current rayon pool: per scene
/// (in order) the original if `params.include_originals`, then copies `0..params.copies`.
/// `grasps` holds each scene's grasp rows (sorted by `grasp_index`); scenes without an entry
/// have none. The output does not depend on the pool's thread count.
pub fn augment_scenes<S: BuildHasher + Sync>(
    scenes: &[SceneRecord],
    grasps: &HashMap<String, Vec<GraspRecord>, S>,
    params: &AugmentParams,
) -> Result<(Vec<SceneRecord>, Vec<GraspRecord>, AugmentCounts), AugmentError> {
    let results: Vec<Result<(Rows, AugmentCounts), AugmentError>> = scenes
        .par_iter()
        .map(|scene| {
            let g = grasps.get(&scene.scene_id).map_or(&[][..], Vec::as_slice);
            process(scene, g, params)
        })
        .collect();
    let mut counts = AugmentCounts::default();
    let (mut s_rows, mut g_rows) = (Vec::new(), Vec::new());
    for r in results {
        let (rows, c) = r?;
        counts.add(c);
        for (s, g) in rows {
            s_rows.push(s);
            g_rows.extend(g);
        }
    }
    Ok((s_rows, g_rows, counts))
}

fn boxed(e: AugmentError) -> StageError {
    StageError::Other(Box::new(e))
}

impl StageKind for Augment {
    type Params = AugmentParams;
    const KIND: &'static str = "augment";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::SCENES),
        grasp_engine::Output::Table(grasp_schema::GRASPS),
    ];

    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
            .required(Table::Scenes.name())
            .required(Table::Grasps.name())
    }

    fn describe(&self) -> &'static str {
        "write augmented copies (one affine per sample: rotate, scale, shift, flip, crop-resize; photometric; depth noise) of its inputs' scenes and grasps"
    }

    fn shardable(&self) -> bool {
        true
    }

    fn validate(&self, p: &AugmentParams, inputs: &BTreeMap<String, String>) -> Result<(), String> {
        if inputs.is_empty() {
            return Err("an augment stage needs at least one input with a scenes table".into());
        }
        if p.copies == 0 && !p.include_originals {
            return Err("copies is 0 and include_originals is false: nothing to write".into());
        }
        if p.batch_size == 0 {
            return Err("batch_size must be at least 1".into());
        }
        p.transform.validate().map_err(|e| format!("transform.{e}"))
    }

    fn run(&self, params: &AugmentParams, ctx: &StageContext) -> Result<(), StageError> {
        let scene_dirs = ctx.input_tables(Table::Scenes);
        if scene_dirs.is_empty() {
            return Err(StageError::msg("no input has a scenes table"));
        }
        let mut by_scene: HashMap<String, Vec<GraspRecord>> = HashMap::new();
        for dir in ctx.input_tables(Table::Grasps) {
            for g in grasp_io::read_records::<GraspRecord>(&dir)? {
                by_scene.entry(g.scene_id.clone()).or_default().push(g);
            }
        }
        for v in by_scene.values_mut() {
            v.sort_by_key(|g| g.grasp_index);
        }
        let total: u64 = scene_dirs
            .iter()
            .map(|d| grasp_io::row_count(d))
            .sum::<Result<u64, _>>()?;
        let bar = ctx.progress(total, "scenes");
        let mut scenes_w = ctx.writer(Table::Scenes)?;
        let mut grasps_w = ctx.writer(Table::Grasps)?;
        let mut counts = AugmentCounts::default();
        let mut position = 0usize;
        for dir in &scene_dirs {
            for batch in TableReader::open(dir, Table::Scenes, params.batch_size)? {
                let batch = batch?;
                let records: Vec<SceneRecord> =
                    grasp_schema::from_batch(&batch).map_err(|source| {
                        grasp_io::IoError::Schema {
                            path: dir.clone(),
                            source,
                        }
                    })?;
                let n = records.len();
                let mine: Vec<SceneRecord> = records
                    .into_iter()
                    .enumerate()
                    .filter(|(i, _)| ctx.shard.is_none_or(|s| s.owns(position + i)))
                    .map(|(_, r)| r)
                    .collect();
                position += n;
                let (s_rows, g_rows, c) =
                    augment_scenes(&mine, &by_scene, params).map_err(boxed)?;
                counts.add(c);
                scenes_w.write_records(&s_rows)?;
                grasps_w.write_records(&g_rows)?;
                bar.inc(n as u64);
            }
        }
        bar.finish_and_clear();
        scenes_w.finish()?;
        grasps_w.finish()?;
        let pct = if counts.rects_in > 0 {
            100.0 * counts.rects_dropped as f64 / counts.rects_in as f64
        } else {
            0.0
        };
        ctx.info(format!(
            "{} scenes → {} augmented copies{}; rectangles: {} kept, {} dropped ({pct:.1}%) as they left the {}×{} output",
            counts.scenes,
            counts.copies,
            if params.include_originals { " (plus the originals)" } else { "" },
            counts.rects_kept,
            counts.rects_dropped,
            params.transform.output_size[0],
            params.transform.output_size[1],
        ));
        tracing::debug!(?counts, "augment counts");
        Ok(())
    }
}
