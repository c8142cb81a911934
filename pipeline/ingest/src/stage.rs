//! The `ingest` and `split` stage kinds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use arrow::array::{Array, StringArray};
use grasp_engine::{StageContext, StageError, StageKind};
use grasp_schema::Table;
use serde::{Deserialize, Serialize};

use crate::split::{self, Scheme};
use crate::{Background, ColorSpace, Format, IngestOptions, JacquardDepth, ingest};

/// Params of an `ingest` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IngestParams {
    /// Dataset format: `cornell`, `jacquard` or `graspnet`.
    pub format: Format,
    /// Dataset root folder, relative to the pipeline file.
    pub root: PathBuf,
    /// `include` (default) or `remove` the background (object masks; Cornell background images).
    #[serde(default)]
    pub background: Background,
    /// Colour space of the stored image: `rgb` (default), `yuv` (BT.601) or `hsv` (OpenCV 8-bit).
    #[serde(default)]
    pub color_space: ColorSpace,
    /// Jacquard depth to read: `perfect` (default) or `stereo`.
    #[serde(default)]
    pub jacquard_depth: JacquardDepth,
    /// Items decoded in parallel per chunk (default 16; keep small for GraspNet).
    #[serde(default = "default_batch")]
    pub batch_size: usize,
}

fn default_batch() -> usize {
    16
}

impl IngestParams {
    fn options(&self) -> IngestOptions {
        IngestOptions {
            background: self.background,
            color_space: self.color_space,
            jacquard_depth: self.jacquard_depth,
            batch_size: self.batch_size.max(1),
        }
    }
}

/// Reads a public grasp dataset into `scenes` and `grasps`.
#[derive(Debug, Default)]
pub struct IngestStage;

impl StageKind for IngestStage {
    type Params = IngestParams;
    const KIND: &'static str = "ingest";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::SCENES),
        grasp_engine::Output::Table(grasp_schema::GRASPS),
    ];

    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }

    fn describe(&self) -> &'static str {
        "read a public grasp dataset (cornell, jacquard, graspnet) into scenes and grasps"
    }

    fn source_paths(&self, params: &IngestParams, base_dir: &Path) -> Vec<PathBuf> {
        vec![base_dir.join(&params.root)]
    }

    fn run(&self, params: &IngestParams, ctx: &StageContext) -> Result<(), StageError> {
        let (format, options) = (params.format, params.options());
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SplitParams {
    /// `object_wise` (default: no object in two subsets) or `image_wise`.
    #[serde(default)]
    pub scheme: Scheme,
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

fn default_k() -> usize {
    5
}

/// Splits the scenes of its inputs into train/val subsets: a `splits` table.
#[derive(Debug, Default)]
pub struct SplitStage;

impl StageKind for SplitStage {
    type Params = SplitParams;
    const KIND: &'static str = "split";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::SPLITS)];

    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new().required(Table::Scenes.name())
    }

    fn describe(&self) -> &'static str {
        "split the scenes of its inputs into train/val folds (image-wise or object-wise, k-fold or holdout)"
    }

    fn validate(&self, p: &SplitParams, inputs: &BTreeMap<String, String>) -> Result<(), String> {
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
        let scheme = p.scheme;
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

#[cfg(test)]
mod tests {
    use grasp_engine::spec::SpecFile;
    use grasp_engine::{Plan, Registry};
    use serde_json::{Value, json};

    use super::*;

    fn plan(yaml: &str) -> Result<Plan, String> {
        let dir = tempfile::tempdir().unwrap();
        let file = SpecFile::parse(&dir.path().join("p.yaml"), yaml.to_owned())
            .map_err(|e| e.to_string())?;
        let mut registry = Registry::new();
        registry.register(IngestStage).register(SplitStage);
        Plan::from_spec(&file, &registry).map_err(|e| e.to_string())
    }

    /// The validated params of typical `ingest` and `split` stages, as they enter the
    /// fingerprint, are the JSON they were when the choices were strings: cached stages of
    /// existing pipelines stay fresh.
    #[test]
    fn canonical_params_are_unchanged() {
        let p = plan(
            "workspace: ws\nstages:\n  \
             jacquard: { kind: ingest, params: { format: jacquard, root: data/jacquard } }\n  \
             graspnet: { kind: ingest, params: { format: graspnet, root: data/g, batch_size: 4, \
             background: remove, color_space: hsv, jacquard_depth: stereo } }\n  \
             splits: { kind: split, inputs: [jacquard], params: { k: 5, seed: 7 } }\n  \
             holdout: { kind: split, inputs: [jacquard], \
             params: { scheme: image_wise, val_fraction: 0.25 } }\n",
        )
        .unwrap();
        let params = |name: &str| p.stage(name).unwrap().params.clone();
        assert_eq!(
            params("jacquard"),
            json!({"background": "include", "batch_size": 16, "color_space": "rgb",
                   "format": "jacquard", "jacquard_depth": "perfect", "root": "data/jacquard"})
        );
        assert_eq!(
            params("graspnet"),
            json!({"background": "remove", "batch_size": 4, "color_space": "hsv",
                   "format": "graspnet", "jacquard_depth": "stereo", "root": "data/g"})
        );
        assert_eq!(
            params("splits"),
            json!({"scheme": "object_wise", "k": 5, "val_fraction": null, "seed": 7})
        );
        assert_eq!(
            params("holdout"),
            json!({"scheme": "image_wise", "k": 5, "val_fraction": 0.25, "seed": 0})
        );
    }

    /// An unknown choice fails validation with serde's message, naming the stage.
    #[test]
    fn unknown_choices_name_the_stage_and_the_choices() {
        let err = plan(
            "workspace: ws\nstages:\n  cornell: { kind: ingest, params: { format: ycb, root: r } }\n",
        )
        .unwrap_err();
        assert!(
            err.contains("stage `cornell`: params: unknown variant `ycb`"),
            "{err}"
        );
        assert!(
            err.contains("expected one of `cornell`, `jacquard`, `graspnet`"),
            "{err}"
        );
        let err = plan(
            "workspace: ws\nstages:\n  \
             a: { kind: ingest, params: { format: cornell, root: r } }\n  \
             s: { kind: split, inputs: [a], params: { scheme: pixel } }\n",
        )
        .unwrap_err();
        assert!(
            err.contains("stage `s`: params: unknown variant `pixel`"),
            "{err}"
        );
        // serde lists the older spellings too.
        assert!(
            err.contains("expected one of `image`, `image-wise`, `image_wise`, `object`, "),
            "{err}"
        );
    }

    /// Every combination of choices round-trips through YAML.
    #[test]
    fn every_ingest_params_round_trips_through_yaml() {
        let mut n = 0;
        for format in Format::ALL {
            for background in [Background::Include, Background::Remove] {
                for color_space in [ColorSpace::Rgb, ColorSpace::Yuv, ColorSpace::Hsv] {
                    for jacquard_depth in [JacquardDepth::Perfect, JacquardDepth::Stereo] {
                        let p = IngestParams {
                            format,
                            root: "data/x".into(),
                            background,
                            color_space,
                            jacquard_depth,
                            batch_size: 3,
                        };
                        let yaml = serde_yaml_ng::to_string(&p).unwrap();
                        assert!(yaml.contains(&format!("format: {format}\n")), "{yaml}");
                        assert_eq!(serde_yaml_ng::from_str::<IngestParams>(&yaml).unwrap(), p);
                        n += 1;
                    }
                }
            }
        }
        assert_eq!(n, 36);
        for scheme in [Scheme::ImageWise, Scheme::ObjectWise] {
            let p = SplitParams {
                scheme,
                k: 3,
                val_fraction: Some(0.5),
                seed: 1,
            };
            let yaml = serde_yaml_ng::to_string(&p).unwrap();
            assert_eq!(serde_yaml_ng::from_str::<SplitParams>(&yaml).unwrap(), p);
        }
    }

    /// The `const`s (or `enum`) of a schema definition.
    fn choices(schema: &Value, def: &str) -> Vec<String> {
        let d = &schema["$defs"][def];
        let values: Vec<&Value> = match (d.get("oneOf"), d.get("enum")) {
            (Some(Value::Array(one_of)), _) => one_of.iter().map(|v| &v["const"]).collect(),
            (_, Some(Value::Array(e))) => e.iter().collect(),
            _ => panic!("`{def}` is not an enum: {d}"),
        };
        values
            .into_iter()
            .map(|v| v.as_str().unwrap().to_owned())
            .collect()
    }

    /// The params' JSON Schema (hence `schemas/pipeline.schema.json`) lists the choices.
    #[test]
    fn the_params_schema_lists_the_choices() {
        let ingest = serde_json::to_value(schemars::schema_for!(IngestParams)).unwrap();
        assert_eq!(
            choices(&ingest, "DatasetFormat"),
            ["cornell", "jacquard", "graspnet"]
        );
        assert_eq!(choices(&ingest, "Background"), ["include", "remove"]);
        assert_eq!(choices(&ingest, "ColorSpace"), ["rgb", "yuv", "hsv"]);
        assert_eq!(choices(&ingest, "JacquardDepth"), ["perfect", "stereo"]);
        let split = serde_json::to_value(schemars::schema_for!(SplitParams)).unwrap();
        assert_eq!(
            choices(&split, "SplitScheme"),
            ["image_wise", "object_wise"]
        );
        assert_eq!(split["properties"]["scheme"]["default"], "object_wise");
        assert_eq!(ingest["properties"]["color_space"]["default"], "rgb");
    }
}
