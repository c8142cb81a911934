//! Rust records of each table, converted to and from Arrow by `serde_arrow` against the
//! canonical schemas of [`crate::tables`] (so the schema stays defined in one place).

use serde::{Deserialize, Serialize, de::DeserializeOwned};

use arrow::record_batch::RecordBatch;

use crate::{SchemaError, Table, validate_schema};

/// A record type that is one row of a table.
pub trait Record: Serialize + DeserializeOwned {
    /// The table this record is a row of.
    const TABLE: Table;
}

/// Converts rows into a batch with the table's canonical schema.
pub fn to_batch<R: Record>(rows: &[R]) -> Result<RecordBatch, SchemaError> {
    let schema = R::TABLE.schema();
    let batch = serde_arrow::to_record_batch(schema.fields(), &rows).map_err(|source| {
        SchemaError::Convert {
            table: R::TABLE.name(),
            source: source.into(),
        }
    })?;
    Ok(RecordBatch::try_new(schema, batch.columns().to_vec())?)
}

/// Converts a batch (validated against the table's schema) back into rows. Extra columns in
/// the batch are ignored.
pub fn from_batch<R: Record>(batch: &RecordBatch) -> Result<Vec<R>, SchemaError> {
    validate_schema(R::TABLE, batch.schema().as_ref())?;
    let schema = R::TABLE.schema();
    let columns = schema
        .fields()
        .iter()
        .map(|f| batch.column_by_name(f.name()).expect("validated").clone())
        .collect::<Vec<_>>();
    serde_arrow::from_arrow(schema.fields(), &columns).map_err(|source| SchemaError::Convert {
        table: R::TABLE.name(),
        source: source.into(),
    })
}

/// A content-derived id: the first 16 bytes of the BLAKE3 hash of the parts, as hex.
/// Each part is length-prefixed so that `["ab", "c"]` and `["a", "bc"]` differ.
pub fn content_id(parts: &[&[u8]]) -> String {
    let mut hasher = blake3::Hasher::new();
    for part in parts {
        hasher.update(&(part.len() as u64).to_le_bytes());
        hasher.update(part);
    }
    let hash = hasher.finalize();
    hash.to_hex()[..32].to_owned()
}

/// An encoded image in the Hugging Face `datasets` layout.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Image {
    /// The encoded file (PNG for everything grasp writes).
    #[serde(with = "serde_bytes")]
    pub bytes: Option<Vec<u8>>,
    /// The original file's path, when there is one.
    pub path: Option<String>,
}

impl Image {
    /// An image held as bytes, with its original path.
    pub fn png(bytes: Vec<u8>, path: Option<String>) -> Image {
        Image {
            bytes: Some(bytes),
            path,
        }
    }
}

/// Environment parameters of a simulated scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimEnv {
    pub gravity_mps2: f64,
    pub terrain: String,
    pub sun_azimuth_rad: f64,
    pub sun_elevation_rad: f64,
    pub rock_count: u32,
    pub seed: u64,
}

/// One row of `scenes`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    pub scene_id: String,
    pub source: String,
    pub object_id: String,
    pub width_px: u32,
    pub height_px: u32,
    pub rgb: Image,
    pub mask: Option<Image>,
    /// See [`crate::encode_depth_m`].
    #[serde(with = "serde_bytes")]
    pub depth_m: Option<Vec<u8>>,
    pub depth_kind: Option<String>,
    pub fx: Option<f64>,
    pub fy: Option<f64>,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
    /// 4×4 row-major.
    pub world_from_camera: Option<Vec<f64>>,
    pub source_path: String,
    pub sim: Option<SimEnv>,
    pub augment_of: Option<String>,
    pub augment_params: Option<String>,
}

impl Record for SceneRecord {
    const TABLE: Table = Table::Scenes;
}

impl SceneRecord {
    /// A scene with the fields every producer sets; the optional ones start empty.
    pub fn new(
        scene_id: String,
        source: String,
        object_id: String,
        (width_px, height_px): (u32, u32),
        rgb: Image,
        source_path: String,
    ) -> SceneRecord {
        SceneRecord {
            scene_id,
            source,
            object_id,
            width_px,
            height_px,
            rgb,
            mask: None,
            depth_m: None,
            depth_kind: None,
            fx: None,
            fy: None,
            cx: None,
            cy: None,
            world_from_camera: None,
            source_path,
            sim: None,
            augment_of: None,
            augment_params: None,
        }
    }
}

/// Simulator details of a grasp trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialDetails {
    pub opening_m: f64,
    pub grasp_depth_m: f64,
    pub contact_left: bool,
    pub contact_right: bool,
    pub lifted_height_m: f64,
    pub steps: u32,
    pub seed: u64,
    /// `reference`, `antipodal` or `manual`: how the grasp was drawn.
    pub sampler: String,
    /// `end`, or the phase a decided-outcome shortcut ended the trial in (`descent`, `close`,
    /// `lift`, `hold`): the lift and the contacts are measured there.
    pub simulated_to: String,
}

/// One row of `grasps`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspRecord {
    pub scene_id: String,
    pub grasp_index: u32,
    pub x_px: f64,
    pub y_px: f64,
    pub width_px: f64,
    pub jaw_px: f64,
    pub theta_rad: f64,
    pub success: bool,
    pub label_source: String,
    pub score: Option<f64>,
    pub trial: Option<TrialDetails>,
}

impl Record for GraspRecord {
    const TABLE: Table = Table::Grasps;
}

/// One row of `predictions`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictionRecord {
    pub run_id: String,
    pub phase: String,
    pub epoch: u32,
    pub checkpoint: String,
    pub subset: String,
    pub scene_id: String,
    pub x_px: f64,
    pub y_px: f64,
    pub width_px: f64,
    pub jaw_px: f64,
    pub theta_rad: f64,
    pub score: Option<f64>,
}

impl Record for PredictionRecord {
    const TABLE: Table = Table::Predictions;
}

/// One row of `metrics`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricRecord {
    pub run_id: String,
    pub phase: String,
    pub epoch: u32,
    pub subset: String,
    pub loss: Option<f64>,
    pub mse: Option<f64>,
    pub rmse: Option<f64>,
    pub mean_iou: Option<f64>,
    pub mean_angle_err_deg: Option<f64>,
    pub accuracy: Option<f64>,
    pub lr: Option<f64>,
    pub seconds: Option<f64>,
    pub images_per_s: Option<f64>,
}

impl Record for MetricRecord {
    const TABLE: Table = Table::Metrics;
}

/// One row of `runs` (lineage). Times are microseconds since the Unix epoch, UTC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub run_id: String,
    pub pipeline: String,
    pub stage: String,
    pub kind: String,
    pub fingerprint: String,
    pub params_json: String,
    pub inputs_json: String,
    pub output_rows_json: String,
    pub started_at: i64,
    pub ended_at: i64,
    pub outcome: String,
    pub error: Option<String>,
    pub log_path: String,
    pub shard: Option<String>,
}

impl Record for RunRecord {
    const TABLE: Table = Table::Runs;
}

/// One row of `splits`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitRecord {
    pub scene_id: String,
    pub scheme: String,
    pub fold: u32,
    pub subset: String,
}

impl Record for SplitRecord {
    const TABLE: Table = Table::Splits;
}
