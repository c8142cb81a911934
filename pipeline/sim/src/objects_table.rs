//! The `objects` table: one row per object model the `objects` stage made.
//!
//! A stage table: defined in this crate (Arrow schema with a doc on every field, and a serde
//! record, in the style of `grasp-schema`), described in the committed `schemas/objects.json`
//! by `grasp schema --write schemas`; it is written with a plain Parquet `ArrowWriter` to
//! `objects/part-00000.parquet` in the stage output.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use arrow::datatypes::{DataType, Field, Schema};
use arrow::record_batch::RecordBatch;
use serde::{Deserialize, Serialize};

/// Name of the table (its folder in a stage output).
pub const OBJECTS_TABLE: &str = "objects";

/// What the table holds (the doc of `schemas/objects.json`).
pub const OBJECTS_DOC: &str = "One row per object model of an `objects` stage: parametric tubes \
    and converted meshes, with their collision parts, mass and inertia, and the files of the model.";

/// One row of `objects`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectRecord {
    pub object_id: String,
    pub kind: String,
    pub source_path: String,
    pub scale: f64,
    pub mass_kg: f64,
    /// 3 values.
    pub com_m: Vec<f64>,
    /// 9 values, row-major.
    pub inertia_kgm2: Vec<f64>,
    pub convex_parts: u32,
    pub urdf_path: String,
    /// 3 values.
    pub bbox_min_m: Vec<f64>,
    /// 3 values.
    pub bbox_max_m: Vec<f64>,
}

fn f(name: &str, data_type: DataType, doc: &str) -> Field {
    Field::new(name, data_type, false).with_metadata(HashMap::from([(
        grasp_schema::META_DOC.to_owned(),
        doc.to_owned(),
    )]))
}

fn fixed(n: i32) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float64, false)), n)
}

/// The Arrow schema of `objects`, with the schema version in its metadata.
pub fn objects_schema() -> Arc<Schema> {
    let fields = vec![
        f(
            "object_id",
            DataType::Utf8,
            "Object identity (the scenes' object_id).",
        ),
        f(
            "kind",
            DataType::Utf8,
            "tube (parametric) or mesh (converted from a file).",
        ),
        f(
            "source_path",
            DataType::Utf8,
            "The source mesh file, or the tube generator and its dimensions.",
        ),
        f(
            "scale",
            DataType::Float64,
            "Factor applied to the source mesh's coordinates.",
        ),
        f("mass_kg", DataType::Float64, "Mass, kg."),
        f(
            "com_m",
            fixed(3),
            "Centre of mass in the object frame, metres.",
        ),
        f(
            "inertia_kgm2",
            fixed(9),
            "Inertia tensor about the centre of mass, object axes, row-major, kg·m².",
        ),
        f(
            "convex_parts",
            DataType::UInt32,
            "Number of convex collision parts (V-HACD).",
        ),
        f(
            "urdf_path",
            DataType::Utf8,
            "The object's URDF, relative to the stage output folder.",
        ),
        f(
            "bbox_min_m",
            fixed(3),
            "Bounding-box minimum of the visual mesh, object frame, metres.",
        ),
        f(
            "bbox_max_m",
            fixed(3),
            "Bounding-box maximum of the visual mesh, object frame, metres.",
        ),
    ];
    let metadata = HashMap::from([
        (
            grasp_schema::META_SCHEMA_VERSION.to_owned(),
            grasp_schema::SCHEMA_VERSION.to_string(),
        ),
        (
            grasp_schema::META_TABLE.to_owned(),
            OBJECTS_TABLE.to_owned(),
        ),
    ]);
    Arc::new(Schema::new_with_metadata(fields, metadata))
}

/// Why the table could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ObjectsTableError {
    #[error("objects table {path}: {message}")]
    Table { path: String, message: String },
}

fn terr(path: &Path, e: &grasp_io::IoError) -> ObjectsTableError {
    ObjectsTableError::Table {
        path: path.display().to_string(),
        message: grasp_schema::error::chain(e).to_string(),
    }
}

/// Rows → a batch with the canonical schema.
pub fn objects_batch(rows: &[ObjectRecord]) -> Result<RecordBatch, arrow::error::ArrowError> {
    grasp_io::stage_table::rows_to_batch(objects_schema(), rows)
}

/// Writes `rows` as one Parquet file.
pub fn write_objects(path: &Path, rows: &[ObjectRecord]) -> Result<(), ObjectsTableError> {
    grasp_io::stage_table::write_rows(path, objects_schema(), rows).map_err(|e| terr(path, &e))
}

/// Reads every Parquet file of an `objects` folder, in file-name order.
pub fn read_objects(dir: &Path) -> Result<Vec<ObjectRecord>, ObjectsTableError> {
    grasp_io::stage_table::read_rows(dir).map_err(|e| terr(dir, &e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_round_trip_through_parquet() {
        let dir = tempfile::tempdir().unwrap();
        let row = ObjectRecord {
            object_id: "tube_000".into(),
            kind: "tube".into(),
            source_path: "tube:…".into(),
            scale: 1.0,
            mass_kg: 0.05,
            com_m: vec![0.0; 3],
            inertia_kgm2: (0..9).map(f64::from).collect(),
            convex_parts: 1,
            urdf_path: "meshes/tube_000/model.urdf".into(),
            bbox_min_m: vec![-0.01, -0.01, -0.06],
            bbox_max_m: vec![0.01, 0.01, 0.06],
        };
        let p = dir.path().join("part-00000.parquet");
        write_objects(&p, std::slice::from_ref(&row)).unwrap();
        assert_eq!(read_objects(dir.path()).unwrap(), vec![row]);
    }
}
