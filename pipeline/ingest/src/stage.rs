//! The `ingest` and `split` stage kinds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use arrow::array::{Array, StringArray};
use grasp_engine::{StageContext, StageError, StageKind};
use grasp_schema::Table;
use serde::{Deserialize, Serialize};

use crate::split::{self, Scheme};
use crate::{Background, ColorSpace, Format, IngestOptions, JacquardDepth, ingest};

/// Params of an `ingest` stage.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IngestParams {
    /// Dataset format: `cornell`, `jacquard` or `graspnet`.
    pub format: String,
    /// Dataset root folder, relative to the pipeline file.
    pub root: PathBuf,
    /// `include` (default) or `remove` the background (object masks; Cornell background images).
    #[serde(default = "default_background")]
    pub background: String,
    /// Colour space of the stored image: `rgb` (default), `yuv` (BT.601) or `hsv` (OpenCV 8-bit).
    #[serde(default = "default_color_space")]
    pub color_space: String,
    /// Jacquard depth to read: `perfect` (default) or `stereo`.
    #[serde(default = "default_jacquard_depth")]
    pub jacquard_depth: String,
    /// Items decoded in parallel per chunk (default 16; keep small for GraspNet).
    #[serde(default = "default_batch")]
    pub batch_size: usize,
}

fn default_background() -> String {
    "include".into()
}
fn default_color_space() -> String {
    "rgb".into()
}
fn default_jacquard_depth() -> String {
    "perfect".into()
}
fn default_batch() -> usize {
    16
}

impl IngestParams {
    fn options(&self) -> Result<(Format, IngestOptions), String> {
        let format = Format::from_str(&self.format).map_err(|e| e.to_string())?;
        let options = IngestOptions {
            background: Background::from_str(&self.background).map_err(|e| e.to_string())?,
            color_space: ColorSpace::from_str(&self.color_space).map_err(|e| e.to_string())?,
            jacquard_depth: JacquardDepth::from_str(&self.jacquard_depth)
                .map_err(|e| e.to_string())?,
            batch_size: self.batch_size.max(1),
        };
        Ok((format, options))
    }
}

/// Reads a public grasp dataset into `scenes` and `grasps`.
#[derive(Debug, Default)]
pub struct IngestStage;

impl StageKind for IngestStage {
    type Params = IngestParams;
    const KIND: &'static str = "ingest";

    fn describe(&self) -> &'static str {
        "read a public grasp dataset (cornell, jacquard, graspnet) into scenes and grasps"
    }

    fn validate(
        &self,
        params: &IngestParams,
        _inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        params.options().map(|_| ())
    }

    fn source_paths(&self, params: &IngestParams, base_dir: &Path) -> Vec<PathBuf> {
        vec![base_dir.join(&params.root)]
    }

    fn run(&self, params: &IngestParams, ctx: &StageContext) -> Result<(), StageError> {
        let (format, options) = params.options().map_err(StageError::Message)?;
        let root = ctx.resolve(&params.root);
        let mut scenes = ctx.writer(Table::Scenes)?;
        let mut grasps = ctx.writer(Table::Grasps)?;
        let bar = ctx.progress(0, "views");
        let mut io_error = None;
        let summary = ingest(format, &root, &options, &mut |chunk| {
            let s: Vec<_> = chunk.iter().map(|i| i.scene.clone()).collect();
            let g: Vec<_> = chunk
                .iter()
                .flat_map(|i| i.grasps.iter().cloned())
                .collect();
            let r = scenes
                .write_records(&s)
                .and_then(|()| grasps.write_records(&g));
            bar.inc(chunk.len() as u64);
            if let Err(e) = r {
                let msg = e.to_string();
                io_error = Some(e);
                return Err(crate::IngestError::Sink(msg.into()));
            }
            Ok(())
        });
        bar.finish_and_clear();
        if let Some(e) = io_error {
            return Err(e.into());
        }
        let summary = summary.map_err(|e| StageError::Other(Box::new(e)))?;
        scenes.finish()?;
        grasps.finish()?;
        for s in &summary.skipped_items {
            ctx.warn(format!("skipped: {}", s.reason));
        }
        for w in &summary.warnings {
            ctx.warn(w);
        }
        ctx.info(format!(
            "{}: {} scenes, {} grasps; skipped {} items and {} rectangles",
            root.display(),
            summary.scenes,
            summary.grasps,
            summary.skipped_items.len(),
            summary.skipped_rectangles
        ));
        let report = serde_json::json!({
            "root": root.display().to_string(),
            "format": params.format,
            "scenes": summary.scenes,
            "grasps": summary.grasps,
            "skipped_rectangles": summary.skipped_rectangles,
            "skipped_items": summary.skipped_items.iter().map(|s| serde_json::json!({
                "path": s.path.display().to_string(), "line": s.line, "reason": s.reason,
            })).collect::<Vec<_>>(),
            "warnings": summary.warnings,
        });
        grasp_io::write_atomic(
            &ctx.out_path("ingest_summary.json")?,
            serde_json::to_string_pretty(&report)
                .expect("json")
                .as_bytes(),
        )?;
        Ok(())
    }
}

/// Params of a `split` stage.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SplitParams {
    /// `object_wise` (default: no object in two subsets) or `image_wise`.
    #[serde(default = "default_scheme")]
    pub scheme: String,
    /// Folds of a k-fold split (default 5). Ignored when `val_fraction` is set.
    #[serde(default = "default_k")]
    pub k: usize,
    /// A single train/val holdout with this share of scenes in `val`, instead of k folds.
    #[serde(default)]
    pub val_fraction: Option<f64>,
    /// Seed of the shuffle (default 0).
    #[serde(default)]
    pub seed: u64,
}

fn default_scheme() -> String {
    "object_wise".into()
}
fn default_k() -> usize {
    5
}

/// Splits the scenes of its inputs into train/val subsets: a `splits` table.
#[derive(Debug, Default)]
pub struct SplitStage;

impl StageKind for SplitStage {
    type Params = SplitParams;
    const KIND: &'static str = "split";

    fn describe(&self) -> &'static str {
        "split the scenes of its inputs into train/val folds (image-wise or object-wise, k-fold or holdout)"
    }

    fn validate(&self, p: &SplitParams, inputs: &BTreeMap<String, String>) -> Result<(), String> {
        Scheme::from_str(&p.scheme).map_err(|e| e.to_string())?;
        if inputs.is_empty() {
            return Err("a split stage needs at least one input with a scenes table".into());
        }
        match p.val_fraction {
            Some(f) if !(0.0..=1.0).contains(&f) => {
                Err(format!("val_fraction must be in [0, 1], got {f}"))
            }
            None if p.k < 2 => Err(format!("k must be at least 2, got {}", p.k)),
            _ => Ok(()),
        }
    }

    fn run(&self, p: &SplitParams, ctx: &StageContext) -> Result<(), StageError> {
        let scheme = Scheme::from_str(&p.scheme).map_err(|e| StageError::msg(e.to_string()))?;
        let mut pairs = Vec::new();
        for dir in ctx.input_tables(Table::Scenes) {
            for batch in grasp_io::TableReader::open_columns(
                &dir,
                Table::Scenes,
                4096,
                &["scene_id", "object_id"],
            )? {
                let batch = batch?;
                let col = |name: &str| {
                    batch
                        .column_by_name(name)
                        .and_then(|c| c.as_any().downcast_ref::<StringArray>().cloned())
                        .ok_or_else(|| {
                            StageError::msg(format!(
                                "{}: column `{name}` is not a string column",
                                dir.display()
                            ))
                        })
                };
                let (ids, objects) = (col("scene_id")?, col("object_id")?);
                for i in 0..ids.len() {
                    pairs.push((ids.value(i).to_owned(), objects.value(i).to_owned()));
                }
            }
        }
        if pairs.is_empty() {
            return Err(StageError::msg("the inputs have no scenes to split"));
        }
        let rows = match p.val_fraction {
            Some(f) => split::holdout(&pairs, scheme, f, p.seed),
            None => split::kfold(&pairs, scheme, p.k, p.seed),
        };
        let mut w = ctx.writer(Table::Splits)?;
        w.write_records(&rows)?;
        w.finish()?;
        ctx.info(format!("{} scenes, {} split rows", pairs.len(), rows.len()));
        Ok(())
    }
}
