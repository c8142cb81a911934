//! The unified grasp schema (v1).
//!
//! Every stage of grasp reads and writes Arrow tables whose schemas are defined here, once.
//! Each table has an Arrow [`Schema`] (with a `doc` entry in every field's metadata) and a
//! plain Rust record type that converts to and from [`RecordBatch`]es.
//!
//! Conventions (see `schemas/README.md`, generated from [`readme_markdown`]):
//! - Image frame: `x_px` is the column (to the right), `y_px` the row (down).
//! - `theta_rad` is the angle of the gripper's opening axis from the image +x axis, positive
//!   counter-clockwise as seen on screen (θ = atan2(−Δy, Δx)), wrapped to [−π/2, π/2).
//! - Depth is metres, little-endian IEEE-754 `float32`, row-major, `0.0` = invalid.
//!
//! The schema version is stamped into every table's Arrow metadata
//! (key [`META_SCHEMA_VERSION`]) and from there into each Parquet file's key-value metadata.

mod def;
mod depth;
pub mod error;
mod json;
mod metric;
mod records;
mod tables;

use std::sync::Arc;

use arrow::datatypes::Schema;
use arrow::record_batch::RecordBatch;
use error::Foreign;

pub use def::{META_HUGGINGFACE, TableDef, field, is_image_type};
pub use depth::{decode_depth_m, encode_depth_m};
pub use json::{readme_markdown, readme_markdown_with, schema_json, type_text};
pub use metric::Metric;
pub use records::{
    GraspRecord, Image, MetricRecord, PredictionRecord, Record, RunRecord, SceneRecord, SimEnv,
    SplitRecord, TrialDetails, content_id, from_batch, to_batch,
};
pub use tables::{
    GRASPS, METRICS, PREDICTION_KEY, PREDICTIONS, RUNS, SCENES, SPLITS, Table, prediction_columns,
};

/// Version of the unified schema. Bump it, and add a migration, on any incompatible change.
pub const SCHEMA_VERSION: u32 = 1;

/// Arrow/Parquet metadata key holding [`SCHEMA_VERSION`].
pub const META_SCHEMA_VERSION: &str = "grasp.schema_version";
/// Arrow/Parquet metadata key holding the table name.
pub const META_TABLE: &str = "grasp.table";
/// Field metadata key holding a field's documentation.
pub const META_DOC: &str = "doc";

/// Errors of schema conversion and validation.
#[derive(Debug, thiserror::Error)]
pub enum SchemaError {
    #[error("table `{table}`: column `{column}` is missing")]
    MissingColumn { table: &'static str, column: String },
    #[error("table `{table}`: column `{column}` has type {found}, expected {expected}")]
    WrongType {
        table: &'static str,
        column: String,
        found: String,
        expected: String,
    },
    #[error("table `{table}`: column `{column}` is nullable in the data but not in schema v1")]
    UnexpectedNullable { table: &'static str, column: String },
    #[error(
        "table `{table}`: schema version {found} is not supported (this build reads {SCHEMA_VERSION})"
    )]
    Version { table: &'static str, found: String },
    #[error("table `{table}`, row {row}: {message}")]
    Row {
        table: &'static str,
        row: usize,
        message: String,
    },
    #[error("depth buffer of {len} bytes does not hold {width_px}×{height_px} float32 values")]
    DepthSize {
        len: usize,
        width_px: u32,
        height_px: u32,
    },
    #[error("converting table `{table}`")]
    Convert {
        table: &'static str,
        #[source]
        source: Foreign<serde_arrow::Error>,
    },
    #[error(transparent)]
    Arrow(Foreign<arrow::error::ArrowError>),
}

impl From<arrow::error::ArrowError> for SchemaError {
    fn from(e: arrow::error::ArrowError) -> Self {
        SchemaError::Arrow(Foreign(e))
    }
}

/// Checks that `found` carries every column of `table`'s schema with the same type and a
/// nullability no looser than the schema's. Extra columns are allowed (forward compatibility).
pub fn validate_schema(table: impl Into<TableDef>, found: &Schema) -> Result<(), SchemaError> {
    let table: TableDef = table.into();
    if let Some(v) = found.metadata().get(META_SCHEMA_VERSION)
        && v.parse::<u32>().ok() != Some(SCHEMA_VERSION)
    {
        return Err(SchemaError::Version {
            table: table.name,
            found: v.clone(),
        });
    }
    let expected = table.schema();
    for field in expected.fields() {
        let Ok(got) = found.field_with_name(field.name()) else {
            return Err(SchemaError::MissingColumn {
                table: table.name,
                column: field.name().clone(),
            });
        };
        if !types_match(got.data_type(), field.data_type()) {
            return Err(SchemaError::WrongType {
                table: table.name,
                column: field.name().clone(),
                found: got.data_type().to_string(),
                expected: field.data_type().to_string(),
            });
        }
        if got.is_nullable() && !field.is_nullable() {
            return Err(SchemaError::UnexpectedNullable {
                table: table.name,
                column: field.name().clone(),
            });
        }
    }
    Ok(())
}

/// Type equality that ignores field metadata and nested nullability flags (Parquet readers
/// do not always preserve them), but not names, kinds or widths.
fn types_match(a: &arrow::datatypes::DataType, b: &arrow::datatypes::DataType) -> bool {
    use arrow::datatypes::DataType as D;
    match (a, b) {
        (D::Struct(fa), D::Struct(fb)) => {
            fa.len() == fb.len()
                && fa
                    .iter()
                    .zip(fb.iter())
                    .all(|(x, y)| x.name() == y.name() && types_match(x.data_type(), y.data_type()))
        }
        (D::FixedSizeList(fa, na), D::FixedSizeList(fb, nb)) => {
            na == nb && types_match(fa.data_type(), fb.data_type())
        }
        (D::List(fa), D::List(fb)) | (D::LargeList(fa), D::LargeList(fb)) => {
            types_match(fa.data_type(), fb.data_type())
        }
        _ => a == b,
    }
}

/// Re-labels a batch with the canonical schema of `table`: the table's columns, taken by
/// name (extra columns dropped), with docs and the version metadata.
pub fn with_table_schema(
    table: impl Into<TableDef>,
    batch: &RecordBatch,
) -> Result<RecordBatch, SchemaError> {
    let table: TableDef = table.into();
    validate_schema(table, batch.schema().as_ref())?;
    let schema: Arc<Schema> = table.schema();
    let columns = schema
        .fields()
        .iter()
        .map(|f| batch.column_by_name(f.name()).expect("validated").clone())
        .collect::<Vec<_>>();
    Ok(RecordBatch::try_new(schema, columns)?)
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    /// Arrow prints an external error's message and returns it as the source too: once here.
    #[test]
    fn an_arrow_error_shows_its_cause_once() {
        let e = SchemaError::from(arrow::error::ArrowError::ExternalError(Box::new(
            std::io::Error::other("disk full"),
        )));
        assert_eq!(error::chain(&e).to_string(), "External error: disk full");
        assert!(e.source().is_none());
    }
}
