//! The Arrow schemas of every table, with a doc string on every field.

use std::sync::Arc;

use arrow::datatypes::{DataType, Field, Fields, Schema, TimeUnit};

use crate::def::{TableDef, field as f};

/// The tables of the unified schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Table {
    /// One row per captured RGB-D view.
    Scenes,
    /// One row per grasp rectangle (label or simulator trial).
    Grasps,
    /// One row per predicted rectangle (top-1 per image) of a trained model.
    Predictions,
    /// One row per run, phase, epoch and subset of training.
    Metrics,
    /// Lineage: one row per stage execution.
    Runs,
    /// One row per scene, split scheme and fold.
    Splits,
}

impl Table {
    /// Every table, in a stable order.
    pub const ALL: [Table; 6] = [
        Table::Scenes,
        Table::Grasps,
        Table::Predictions,
        Table::Metrics,
        Table::Runs,
        Table::Splits,
    ];

    /// The table's name: its folder name in a workspace and its SQL name.
    pub const fn name(self) -> &'static str {
        self.def().name
    }

    /// Looks a table up by name.
    pub fn from_name(name: &str) -> Option<Table> {
        Table::ALL.into_iter().find(|t| t.name() == name)
    }

    /// One sentence on what a row is.
    pub const fn doc(self) -> &'static str {
        self.def().doc
    }

    /// The table's canonical Arrow schema, with the schema version in its metadata.
    pub fn schema(self) -> Arc<Schema> {
        self.def().schema()
    }

    /// The table's definition.
    pub const fn def(self) -> TableDef {
        match self {
            Table::Scenes => SCENES,
            Table::Grasps => GRASPS,
            Table::Predictions => PREDICTIONS,
            Table::Metrics => METRICS,
            Table::Runs => RUNS,
            Table::Splits => SPLITS,
        }
    }
}

impl From<Table> for TableDef {
    fn from(t: Table) -> TableDef {
        t.def()
    }
}

const OWNER: &str = env!("CARGO_PKG_NAME");

/// `scenes`: one row per captured RGB-D view (a dataset image or a simulated render).
pub const SCENES: TableDef = TableDef::new(
    "scenes",
    "One row per captured RGB-D view (a dataset image or a simulated render).",
    OWNER,
    scenes_fields,
);
/// `grasps`: one row per grasp rectangle (label or simulator trial).
pub const GRASPS: TableDef = TableDef::new(
    "grasps",
    "One row per grasp rectangle of a scene: a dataset label or a simulated trial, successes and failures.",
    OWNER,
    grasps_fields,
);
/// `predictions`: one row per predicted rectangle of a model at a checkpoint.
pub const PREDICTIONS: TableDef = TableDef::new(
    "predictions",
    "One row per predicted rectangle (top-1 per image) of a model at a checkpoint.",
    OWNER,
    predictions_fields,
);
/// `metrics`: one row per training run, phase, epoch and subset.
pub const METRICS: TableDef = TableDef::new(
    "metrics",
    "One row per training run, phase, epoch and subset.",
    OWNER,
    metrics_fields,
);
/// `runs`: lineage, one row per stage execution.
pub const RUNS: TableDef = TableDef::new(
    "runs",
    "Lineage: one row per stage execution of a pipeline.",
    OWNER,
    runs_fields,
);
/// `splits`: which subset each scene belongs to.
pub const SPLITS: TableDef = TableDef::new(
    "splits",
    "Which subset each scene belongs to, per split scheme and fold.",
    OWNER,
    splits_fields,
);

impl std::fmt::Display for Table {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The Hugging Face `datasets` Image layout: `struct<bytes: binary, path: string>`.
pub(crate) fn image_type() -> DataType {
    DataType::Struct(Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ]))
}

pub(crate) fn sim_env_type() -> DataType {
    DataType::Struct(Fields::from(vec![
        f(
            "gravity_mps2",
            DataType::Float64,
            false,
            "Gravity magnitude, m/s².",
        ),
        f(
            "terrain",
            DataType::Utf8,
            false,
            "Ground kind: plane, textured, dem, heightmap, procedural.",
        ),
        f(
            "sun_azimuth_rad",
            DataType::Float64,
            false,
            "Sun azimuth, radians from +x towards +y (world).",
        ),
        f(
            "sun_elevation_rad",
            DataType::Float64,
            false,
            "Sun elevation above the horizon, radians.",
        ),
        f(
            "rock_count",
            DataType::UInt32,
            false,
            "Rocks scattered in the scene.",
        ),
        f("seed", DataType::UInt64, false, "Seed of this scene."),
    ]))
}

pub(crate) fn trial_type() -> DataType {
    DataType::Struct(Fields::from(vec![
        f(
            "opening_m",
            DataType::Float64,
            false,
            "Gripper opening at closure, metres.",
        ),
        f(
            "grasp_depth_m",
            DataType::Float64,
            false,
            "Camera-z depth of the grasp target, metres.",
        ),
        f(
            "contact_left",
            DataType::Boolean,
            false,
            "Left pad touched the object.",
        ),
        f(
            "contact_right",
            DataType::Boolean,
            false,
            "Right pad touched the object.",
        ),
        f(
            "lifted_height_m",
            DataType::Float64,
            false,
            "Object height gain after the lift, metres.",
        ),
        f(
            "steps",
            DataType::UInt32,
            false,
            "Physics steps the trial took.",
        ),
        f("seed", DataType::UInt64, false, "Seed of this trial."),
        f(
            "sampler",
            DataType::Utf8,
            false,
            "How the trial's grasp was drawn: reference (the reference's random width, pixel and yaw), antipodal (a proposal across the object's local width, centred on it), manual.",
        ),
        f(
            "simulated_to",
            DataType::Utf8,
            false,
            "How far the trial was simulated: end (every step of every phase), or the phase a decided-outcome shortcut ended it in: descent (the pads came down on top of the object), close (shut on nothing), lift or hold (the object fell out of reach). lifted_height_m and the contact flags are measured there, not at the end of the hold.",
        ),
    ]))
}

fn rect_fields() -> Vec<Field> {
    vec![
        f(
            "x_px",
            DataType::Float64,
            false,
            "Rectangle centre column, pixels.",
        ),
        f(
            "y_px",
            DataType::Float64,
            false,
            "Rectangle centre row, pixels (y down).",
        ),
        f(
            "width_px",
            DataType::Float64,
            false,
            "Gripper opening: length along the opening axis, pixels.",
        ),
        f(
            "jaw_px",
            DataType::Float64,
            false,
            "Finger-pad size: length across the opening axis, pixels.",
        ),
        f(
            "theta_rad",
            DataType::Float64,
            false,
            "Opening-axis angle from image +x, counter-clockwise on screen, radians in [-π/2, π/2).",
        ),
    ]
}

fn scenes_fields() -> Vec<Field> {
    vec![
        f(
            "scene_id",
            DataType::Utf8,
            false,
            "Stable, content-derived id (hex of a BLAKE3 hash).",
        ),
        f(
            "source",
            DataType::Utf8,
            false,
            "Where the view comes from: sim, cornell, jacquard, graspnet, …",
        ),
        f(
            "object_id",
            DataType::Utf8,
            false,
            "Object identity, the unit of object-wise splits.",
        ),
        f("width_px", DataType::UInt32, false, "Image width, pixels."),
        f(
            "height_px",
            DataType::UInt32,
            false,
            "Image height, pixels.",
        ),
        f(
            "rgb",
            image_type(),
            // Never null in a grasp table; nullable in Arrow because `datasets` only opens a
            // nullable column as an `Image` feature (its own schemas are all nullable).
            true,
            "Colour image: PNG bytes (and optional original path), the Hugging Face Image layout; never null.",
        ),
        f(
            "mask",
            image_type(),
            true,
            "Object mask as an 8-bit grey PNG (0 = background), when known.",
        ),
        f(
            "depth_m",
            DataType::Binary,
            true,
            "Depth in metres: width_px×height_px little-endian float32, row-major; 0.0 = invalid.",
        ),
        f(
            "depth_kind",
            DataType::Utf8,
            true,
            "What depth measures: camera_z, range (distance from a centre), stereo (camera_z with holes).",
        ),
        f(
            "fx",
            DataType::Float64,
            true,
            "Focal length along x, pixels.",
        ),
        f(
            "fy",
            DataType::Float64,
            true,
            "Focal length along y, pixels.",
        ),
        f(
            "cx",
            DataType::Float64,
            true,
            "Principal point column, pixels.",
        ),
        f(
            "cy",
            DataType::Float64,
            true,
            "Principal point row, pixels.",
        ),
        f(
            "world_from_camera",
            DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float64, false)), 16),
            true,
            "Camera pose: 4×4 row-major transform from camera (x right, y down, z forward) to world, metres.",
        ),
        f(
            "source_path",
            DataType::Utf8,
            false,
            "Provenance: the original file or generator this view came from.",
        ),
        f(
            "sim",
            sim_env_type(),
            true,
            "Environment of a simulated scene.",
        ),
        f(
            "augment_of",
            DataType::Utf8,
            true,
            "For augmented copies: scene_id of the original.",
        ),
        f(
            "augment_params",
            DataType::Utf8,
            true,
            "For augmented copies: the transform's parameters as JSON.",
        ),
    ]
}

fn grasps_fields() -> Vec<Field> {
    let mut v = vec![
        f(
            "scene_id",
            DataType::Utf8,
            false,
            "Scene this rectangle belongs to.",
        ),
        f(
            "grasp_index",
            DataType::UInt32,
            false,
            "Index of the rectangle within its scene.",
        ),
    ];
    v.extend(rect_fields());
    v.extend([
        f(
            "success",
            DataType::Boolean,
            false,
            "Positive label or successful trial.",
        ),
        f(
            "label_source",
            DataType::Utf8,
            false,
            "Who labelled it: human, dataset, sim_trial.",
        ),
        f(
            "score",
            DataType::Float64,
            true,
            "Dataset quality score, when the dataset gives one.",
        ),
        f(
            "trial",
            trial_type(),
            true,
            "Simulator trial details (label_source = sim_trial).",
        ),
    ]);
    v
}

/// The columns that identify a prediction: tables keyed by predictions (evaluate's `matches`)
/// start with them.
pub const PREDICTION_KEY: [&str; 6] = [
    "run_id",
    "phase",
    "epoch",
    "checkpoint",
    "subset",
    "scene_id",
];

/// The `predictions` columns named in `names`, in the table's order, with its types, nullability
/// and docs: the one definition of a prediction's columns for the tables that repeat them.
pub fn prediction_columns(names: &[&str]) -> Vec<Field> {
    let fields = predictions_fields();
    debug_assert!(
        names.iter().all(|n| fields.iter().any(|f| f.name() == n)),
        "not a predictions column: {names:?}"
    );
    fields
        .into_iter()
        .filter(|f| names.contains(&f.name().as_str()))
        .collect()
}

fn predictions_fields() -> Vec<Field> {
    let mut v = vec![
        f(
            "run_id",
            DataType::Utf8,
            false,
            "Training run (stage name and fingerprint).",
        ),
        f(
            "phase",
            DataType::Utf8,
            false,
            "Training phase (e.g. head, full, finetune).",
        ),
        f(
            "epoch",
            DataType::UInt32,
            false,
            "Epoch of the checkpoint that predicted.",
        ),
        f(
            "checkpoint",
            DataType::Utf8,
            false,
            "Which checkpoint: first, middle, last or best.",
        ),
        f("subset", DataType::Utf8, false, "train, val or test."),
        f(
            "scene_id",
            DataType::Utf8,
            false,
            "Scene that was predicted.",
        ),
    ];
    v.extend(rect_fields());
    v.push(f(
        "score",
        DataType::Float64,
        true,
        "Model confidence, when it has one.",
    ));
    v
}

fn metrics_fields() -> Vec<Field> {
    let keys = [
        f("run_id", DataType::Utf8, false, "Training run."),
        f("phase", DataType::Utf8, false, "Training phase."),
        f("epoch", DataType::UInt32, false, "Epoch, from 0."),
        f("subset", DataType::Utf8, false, "train, val or test."),
    ];
    let scores = crate::Metric::ALL.map(|m| f(m.name(), DataType::Float64, true, m.doc()));
    let rest = [
        f(
            "lr",
            DataType::Float64,
            true,
            "Learning rate at the end of the epoch.",
        ),
        f(
            "seconds",
            DataType::Float64,
            true,
            "Wall time of the epoch, seconds.",
        ),
        f(
            "images_per_s",
            DataType::Float64,
            true,
            "Throughput, images per second.",
        ),
    ];
    keys.into_iter().chain(scores).chain(rest).collect()
}

fn runs_fields() -> Vec<Field> {
    let ts = DataType::Timestamp(TimeUnit::Microsecond, Some("UTC".into()));
    vec![
        f(
            "run_id",
            DataType::Utf8,
            false,
            "Unique id of this execution.",
        ),
        f(
            "pipeline",
            DataType::Utf8,
            false,
            "Path of the pipeline file.",
        ),
        f("stage", DataType::Utf8, false, "Stage name."),
        f("kind", DataType::Utf8, false, "Stage kind."),
        f(
            "fingerprint",
            DataType::Utf8,
            false,
            "Fingerprint of kind, params, inputs and engine version.",
        ),
        f(
            "params_json",
            DataType::Utf8,
            false,
            "Validated params as JSON.",
        ),
        f(
            "inputs_json",
            DataType::Utf8,
            false,
            "Input stage names and their fingerprints, as JSON.",
        ),
        f(
            "output_rows_json",
            DataType::Utf8,
            false,
            "Rows written per output table, as JSON.",
        ),
        f("started_at", ts.clone(), false, "Start time, UTC."),
        f("ended_at", ts, false, "End time, UTC."),
        f("outcome", DataType::Utf8, false, "done, skipped, failed."),
        f(
            "error",
            DataType::Utf8,
            true,
            "The error chain when it failed.",
        ),
        f(
            "log_path",
            DataType::Utf8,
            false,
            "Log file of the execution, relative to the workspace.",
        ),
        f("shard", DataType::Utf8, true, "I/N when run as a shard."),
    ]
}

fn splits_fields() -> Vec<Field> {
    vec![
        f("scene_id", DataType::Utf8, false, "Scene."),
        f(
            "scheme",
            DataType::Utf8,
            false,
            "Split scheme: image_wise or object_wise, with k-fold or holdout.",
        ),
        f(
            "fold",
            DataType::UInt32,
            false,
            "Fold index (0 for a holdout).",
        ),
        f("subset", DataType::Utf8, false, "train, val or test."),
    ]
}
