//! The `objects` table: one row per object model the `objects` stage made.
//!
//! A stage table: defined in this crate (Arrow schema with a doc on every field, and a serde
//! record, in the style of `grasp-schema`), described in the committed `schemas/objects.json`
//! by `grasp schema --write schemas`; the stage writes it through `ctx.writer(OBJECTS)` like
//! every table. [`input_objects`] loads the models of a stage's `objects` inputs: the one
//! loader of `simulate`, `label` and `execute`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::datatypes::{DataType, Field};
use arrow::record_batch::RecordBatch;
use grasp_engine::InputOutput;
use grasp_schema::TableDef;
use serde::{Deserialize, Serialize};

use crate::mesh::MeshError;
use crate::objects::{ObjectKind, ObjectModel, read_urdf};

/// The `objects` table, owned by this crate.
pub const OBJECTS: TableDef = TableDef::new(
    "objects",
    "One row per object model of an `objects` stage: parametric tubes and converted meshes, with \
     their collision parts, mass and inertia, and the files of the model.",
    env!("CARGO_PKG_NAME"),
    objects_fields,
);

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
    grasp_schema::field(name, data_type, false, doc)
}

fn fixed(n: i32) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float64, false)), n)
}

fn objects_fields() -> Vec<Field> {
    vec![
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
    ]
}

/// Why the table could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ObjectsTableError {
    #[error("objects table {}", path.display())]
    Table {
        path: PathBuf,
        #[source]
        source: Box<grasp_io::IoError>,
    },
    #[error("object `{object_id}` of `{stage}`")]
    Model {
        stage: String,
        object_id: String,
        #[source]
        source: MeshError,
    },
}

fn terr(path: &Path, e: grasp_io::IoError) -> ObjectsTableError {
    ObjectsTableError::Table {
        path: path.to_owned(),
        source: Box::new(e),
    }
}

/// The object models of every input whose manifest lists an `objects` table, in input and row
/// order, each with the name of the stage it came from. URDF paths are relative to that
/// stage's output folder.
pub fn input_objects(
    inputs: &[InputOutput],
) -> Result<Vec<(Arc<ObjectModel>, String)>, ObjectsTableError> {
    let mut out = Vec::new();
    for input in inputs {
        let Some(dir) = input.table_dir(OBJECTS.name) else {
            continue;
        };
        for r in read_objects(&dir)? {
            let kind = if r.kind == "tube" {
                ObjectKind::Tube
            } else {
                ObjectKind::Mesh
            };
            let urdf = input.dir.join(&r.urdf_path);
            let m = read_urdf(&r.object_id, kind, &r.source_path, r.scale, &urdf).map_err(
                |source| ObjectsTableError::Model {
                    stage: input.stage.clone(),
                    object_id: r.object_id.clone(),
                    source,
                },
            )?;
            out.push((Arc::new(m), input.stage.clone()));
        }
    }
    Ok(out)
}

/// Rows → a batch with the canonical schema.
pub fn objects_batch(rows: &[ObjectRecord]) -> Result<RecordBatch, arrow::error::ArrowError> {
    grasp_io::stage_table::rows_to_batch(OBJECTS.schema(), rows)
}

/// Writes `rows` into an `objects` folder (outside a stage; a stage writes through
/// `ctx.writer(OBJECTS)`).
pub fn write_objects(dir: &Path, rows: &[ObjectRecord]) -> Result<(), ObjectsTableError> {
    grasp_io::stage_table::write_rows(dir, OBJECTS, rows)
        .map(drop)
        .map_err(|e| terr(dir, e))
}

/// Reads every Parquet file of an `objects` folder, in file-name order.
pub fn read_objects(dir: &Path) -> Result<Vec<ObjectRecord>, ObjectsTableError> {
    grasp_io::stage_table::read_rows(dir, OBJECTS).map_err(|e| terr(dir, e))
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
        write_objects(dir.path(), std::slice::from_ref(&row)).unwrap();
        assert_eq!(read_objects(dir.path()).unwrap(), vec![row]);
    }
}
