//! Tables as polars `DataFrame`s, handed over through the Arrow C Data Interface without
//! copying buffers (feature `polars`).
//!
//! arrow-rs and polars each have their own Arrow implementation. Both speak the
//! [C Data Interface](https://arrow.apache.org/docs/format/CDataInterface.html): every column of
//! every batch is exported with `arrow::ffi` and imported with `polars_arrow::ffi`, so polars
//! references the very buffers the Parquet reader filled; they are freed when the last side lets
//! go of them (the exported array's release callback runs when polars drops its chunk).
//!
//! What polars does after the import is its own business: it keeps primitive, boolean, list and
//! fixed-size-list buffers as they are, and turns `Utf8`/`Binary` columns into its view types,
//! which allocates 16 bytes of view per row but still points at the original value bytes (long
//! values such as PNG and depth bytes are not copied). Struct columns whose parent is null get
//! their children's validity merged by polars.
//!
//! The polars build has `dtype-struct` and `dtype-array` only: the `runs` table's timestamps
//! (`dtype-datetime`) are refused with [`PolarsInteropError::Import`].

// The C Data Interface is a C ABI: handing a struct from one Rust implementation of it to the
// other is a reinterpretation that the compiler cannot check, so this module, and only this
// module, needs `unsafe`. Each block states why it is sound.
#![allow(unsafe_code)]

use std::path::Path;

use arrow::array::{Array as _, ArrayRef};
use arrow::datatypes::Field;
use arrow::error::ArrowError;
use arrow::ffi::{FFI_ArrowArray, FFI_ArrowSchema};
use arrow::record_batch::RecordBatch;
use grasp_schema::Table;
use grasp_schema::error::Foreign;
use polars::error::PolarsError;
use polars::frame::DataFrame;
use polars::prelude::{Column, IntoColumn as _, Series};
use polars_arrow::ffi::{ArrowArray as PlArrowArray, ArrowSchema as PlArrowSchema};

use crate::IoError;

// Both pairs are `#[repr(C)]` structs of the C Data Interface (same fields, same order, same
// types up to the pointee of their `release` callbacks). Checked here so that a change in either
// crate fails the build instead of corrupting memory.
const _: () = {
    assert!(size_of::<FFI_ArrowArray>() == size_of::<PlArrowArray>());
    assert!(align_of::<FFI_ArrowArray>() == align_of::<PlArrowArray>());
    assert!(size_of::<FFI_ArrowSchema>() == size_of::<PlArrowSchema>());
    assert!(align_of::<FFI_ArrowSchema>() == align_of::<PlArrowSchema>());
};

/// Errors of handing tables to polars.
#[derive(Debug, thiserror::Error)]
pub enum PolarsInteropError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("batch {batch}: {found} does not match batch 0's {expected}")]
    SchemaMismatch {
        batch: usize,
        expected: String,
        found: String,
    },
    #[error("column {column}: exporting to the Arrow C Data Interface")]
    Export {
        column: String,
        #[source]
        source: Foreign<ArrowError>,
    },
    #[error("column {column}: importing into polars")]
    Import {
        column: String,
        #[source]
        source: Foreign<PolarsError>,
    },
    #[error("building the polars DataFrame")]
    Frame {
        #[source]
        source: Foreign<PolarsError>,
    },
}

/// Reads a whole table folder (see [`crate::read_batches`]) into a polars `DataFrame`, one chunk
/// per batch. A table without rows gives an empty frame with the table's columns.
pub fn read_table_polars(dir: &Path, table: Table) -> Result<DataFrame, PolarsInteropError> {
    let mut batches = crate::read_batches(dir, table)?;
    if batches.is_empty() {
        batches.push(RecordBatch::new_empty(table.schema()));
    }
    to_polars(&batches)
}

/// Hands Arrow batches to polars without copying their buffers: every column becomes a
/// `Series` with one chunk per batch. All batches must have the same column names and types.
/// No batches give a frame without columns.
pub fn to_polars(batches: &[RecordBatch]) -> Result<DataFrame, PolarsInteropError> {
    let Some(first) = batches.first() else {
        return Ok(DataFrame::empty());
    };
    let schema = first.schema();
    for (index, batch) in batches.iter().enumerate().skip(1) {
        let same = batch.num_columns() == schema.fields().len()
            && batch
                .schema_ref()
                .fields()
                .iter()
                .zip(schema.fields())
                .all(|(a, b)| a.name() == b.name() && a.data_type() == b.data_type());
        if !same {
            return Err(PolarsInteropError::SchemaMismatch {
                batch: index,
                expected: describe(first),
                found: describe(batch),
            });
        }
    }

    let height = batches.iter().map(RecordBatch::num_rows).sum();
    let mut columns: Vec<Column> = Vec::with_capacity(schema.fields().len());
    for (i, field) in schema.fields().iter().enumerate() {
        let import_err = |source| PolarsInteropError::Import {
            column: field.name().clone(),
            source: Foreign(source),
        };
        let mut pl_field = None;
        let mut chunks = Vec::with_capacity(batches.len());
        for batch in batches {
            let (f, chunk) = export_import(field, batch.column(i))?;
            pl_field.get_or_insert(f);
            chunks.push(chunk);
        }
        let pl_field = pl_field.expect("at least one batch");
        let series = Series::try_from((&pl_field, chunks)).map_err(import_err)?;
        columns.push(series.into_column());
    }
    DataFrame::new(height, columns).map_err(|source| PolarsInteropError::Frame {
        source: Foreign(source),
    })
}

fn describe(batch: &RecordBatch) -> String {
    let fields: Vec<String> = batch
        .schema_ref()
        .fields()
        .iter()
        .map(|f| format!("{}: {}", f.name(), f.data_type()))
        .collect();
    format!("schema ({})", fields.join(", "))
}

/// Moves one array from arrow-rs to polars-arrow through the C Data Interface.
fn export_import(
    field: &Field,
    array: &ArrayRef,
) -> Result<
    (
        polars_arrow::datatypes::Field,
        polars_arrow::array::ArrayRef,
    ),
    PolarsInteropError,
> {
    let column = || field.name().clone();
    // The schema carries the field's name, nullability and metadata; the array holds new
    // references to the batch's buffers (no copy, except a re-based validity bitmap for a sliced
    // array whose bitmap is offset differently from its data).
    let c_schema =
        FFI_ArrowSchema::try_from(field).map_err(|source| PolarsInteropError::Export {
            column: column(),
            source: Foreign(source),
        })?;
    let c_array = FFI_ArrowArray::new(&array.to_data());

    // SAFETY: `FFI_ArrowSchema` and polars' `ArrowSchema` are both the C Data Interface's
    // `struct ArrowSchema`, `#[repr(C)]` with the same layout (asserted above), so the pointer
    // cast yields a valid reference to the same, live, properly initialised struct. arrow-rs
    // filled it per the specification (non-null format, children, release callback), which is
    // what `import_field_from_c` requires. The import only reads it and copies what it needs
    // into an owned `Field`; `c_schema` keeps ownership and releases it when dropped below.
    let pl_field = unsafe {
        let c_schema = &*std::ptr::from_ref(&c_schema).cast::<PlArrowSchema>();
        polars_arrow::ffi::import_field_from_c(c_schema)
    }
    .map_err(|source| PolarsInteropError::Import {
        column: column(),
        source: Foreign(source),
    })?;

    // SAFETY: same layout argument for `struct ArrowArray` (asserted above; `transmute` also
    // checks the size at compile time). The transmute moves the struct, so ownership of the
    // exported array passes to polars exactly once: arrow-rs' `Drop` does not run on the moved
    // value, and polars calls the `release` callback (arrow-rs' own, whose argument is the same
    // C struct) when it drops the imported array, which frees arrow-rs' references to the
    // buffers. The array was produced by `FFI_ArrowArray::new` per the specification, its
    // buffers are immutable `arrow::buffer::Buffer`s that nothing writes to while shared, and
    // `pl_field.dtype` was imported from the schema exported for this very array, so the
    // buffers, lengths and children polars reads match the data type it is told.
    let chunk = unsafe {
        let c_array = std::mem::transmute::<FFI_ArrowArray, PlArrowArray>(c_array);
        polars_arrow::ffi::import_array_from_c(c_array, pl_field.dtype.clone())
    }
    .map_err(|source| PolarsInteropError::Import {
        column: column(),
        source: Foreign(source),
    })?;
    Ok((pl_field, chunk))
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{AsArray as _, BinaryArray, Float64Array};
    use arrow::datatypes::{DataType, Float64Type, Schema};
    use grasp_schema::{GraspRecord, Image, SceneRecord, SimEnv, TrialDetails, encode_depth_m};

    use super::*;
    use crate::{TableWriter, WriteOptions};

    fn scene(i: u32, with_optional: bool) -> SceneRecord {
        let (w, h) = (3 + i, 2);
        let depth: Vec<f32> = (0..w * h).map(|k| 0.5 + k as f32 * 0.25).collect();
        SceneRecord {
            scene_id: format!("scene-{i}"),
            source: "sim".into(),
            object_id: format!("obj-{}", i % 2),
            width_px: w,
            height_px: h,
            rgb: Image::png(
                [b"\x89PNG\r\n\x1a\n".as_slice(), &[i as u8; 40]].concat(),
                Some(format!("rgb/{i}.png")),
            ),
            mask: with_optional.then(|| Image::png(vec![7, 7, i as u8], None)),
            depth_m: with_optional.then(|| encode_depth_m(&depth)),
            depth_kind: with_optional.then(|| "camera_z".into()),
            fx: Some(500.0 + f64::from(i)),
            fy: Some(501.0),
            cx: Some(1.5),
            cy: Some(1.0),
            world_from_camera: with_optional.then(|| {
                (0..16)
                    .map(|k| f64::from(k) + f64::from(i) * 100.0)
                    .collect()
            }),
            source_path: format!("gen/{i}"),
            sim: with_optional.then(|| SimEnv {
                gravity_mps2: 1.62,
                terrain: "regolith".into(),
                sun_azimuth_rad: 0.5,
                sun_elevation_rad: 0.25,
                rock_count: 10 + i,
                seed: u64::MAX - u64::from(i),
            }),
            augment_of: None,
            augment_params: None,
        }
    }

    fn grasp(i: u32) -> GraspRecord {
        GraspRecord {
            scene_id: format!("scene-{}", i / 2),
            grasp_index: i,
            x_px: 10.0 + f64::from(i),
            y_px: 20.5,
            width_px: 30.0,
            jaw_px: 8.0,
            theta_rad: -0.25 * f64::from(i),
            success: i.is_multiple_of(2),
            label_source: if i == 0 { "sim_trial" } else { "dataset" }.into(),
            score: (i != 1).then_some(0.75),
            trial: (i == 0).then_some(TrialDetails {
                opening_m: 0.04,
                grasp_depth_m: 0.01,
                contact_left: true,
                contact_right: false,
                lifted_height_m: 0.1,
                steps: 240,
                seed: 42,
                sampler: "reference".into(),
                simulated_to: "end".into(),
            }),
        }
    }

    #[test]
    fn grasps_round_trip_into_polars_with_one_chunk_per_batch() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grasps");
        let records: Vec<GraspRecord> = (0..5).map(grasp).collect();
        let mut w = TableWriter::create(&path, Table::Grasps, WriteOptions::default()).unwrap();
        w.write_records(&records[..3]).unwrap();
        w.finish().unwrap();
        // Two batches, so two chunks per column.
        let mut batches = crate::read_batches(&path, Table::Grasps).unwrap();
        batches.push(grasp_schema::to_batch(&records[3..]).unwrap());

        let df = to_polars(&batches).unwrap();
        assert_eq!(df.height(), 5);
        let names: Vec<&str> = df
            .get_column_names()
            .into_iter()
            .map(polars::prelude::PlSmallStr::as_str)
            .collect();
        let schema = Table::Grasps.schema();
        let expected: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
        assert_eq!(names, expected);
        assert_eq!(df.column("x_px").unwrap().f64().unwrap().chunks().len(), 2);

        for (i, r) in records.iter().enumerate() {
            assert_eq!(
                df.column("scene_id").unwrap().str().unwrap().get(i),
                Some(r.scene_id.as_str())
            );
            assert_eq!(
                df.column("grasp_index").unwrap().u32().unwrap().get(i),
                Some(r.grasp_index)
            );
            assert_eq!(
                df.column("x_px").unwrap().f64().unwrap().get(i),
                Some(r.x_px)
            );
            assert_eq!(
                df.column("theta_rad").unwrap().f64().unwrap().get(i),
                Some(r.theta_rad)
            );
            assert_eq!(
                df.column("success").unwrap().bool().unwrap().get(i),
                Some(r.success)
            );
            assert_eq!(df.column("score").unwrap().f64().unwrap().get(i), r.score);
            assert_eq!(
                df.column("trial").unwrap().is_null().get(i),
                Some(r.trial.is_none())
            );
        }
        let trial = df.column("trial").unwrap().struct_().unwrap();
        assert_eq!(
            trial.field_by_name("steps").unwrap().u32().unwrap().get(0),
            Some(240)
        );
        assert_eq!(
            trial.field_by_name("seed").unwrap().u64().unwrap().get(0),
            Some(42)
        );
        assert_eq!(
            trial
                .field_by_name("contact_right")
                .unwrap()
                .bool()
                .unwrap()
                .get(0),
            Some(false)
        );
    }

    #[test]
    fn scenes_round_trip_into_polars() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scenes");
        let records: Vec<SceneRecord> = (0..3).map(|i| scene(i, i != 1)).collect();
        let mut w = TableWriter::create(&path, Table::Scenes, WriteOptions::default()).unwrap();
        w.write_records(&records).unwrap();
        w.finish().unwrap();

        let df = read_table_polars(&path, Table::Scenes).unwrap();
        assert_eq!(df.height(), 3);
        assert_eq!(df.width(), Table::Scenes.schema().fields().len());
        let rgb = df.column("rgb").unwrap().struct_().unwrap();
        let rgb_bytes = rgb.field_by_name("bytes").unwrap();
        let rgb_path = rgb.field_by_name("path").unwrap();
        let mask = df.column("mask").unwrap();
        let mask_bytes = mask.struct_().unwrap().field_by_name("bytes").unwrap();
        let pose = df.column("world_from_camera").unwrap().array().unwrap();
        let sim = df.column("sim").unwrap().struct_().unwrap();
        for (i, r) in records.iter().enumerate() {
            assert_eq!(
                df.column("scene_id").unwrap().str().unwrap().get(i),
                Some(r.scene_id.as_str())
            );
            assert_eq!(
                df.column("width_px").unwrap().u32().unwrap().get(i),
                Some(r.width_px)
            );
            assert_eq!(rgb_bytes.binary().unwrap().get(i), r.rgb.bytes.as_deref());
            assert_eq!(rgb_path.str().unwrap().get(i), r.rgb.path.as_deref());
            assert_eq!(mask.is_null().get(i), Some(r.mask.is_none()));
            assert_eq!(
                mask_bytes.binary().unwrap().get(i),
                r.mask.as_ref().and_then(|m| m.bytes.as_deref())
            );
            assert_eq!(
                df.column("depth_m").unwrap().binary().unwrap().get(i),
                r.depth_m.as_deref()
            );
            assert_eq!(df.column("fx").unwrap().f64().unwrap().get(i), r.fx);
            let got_pose: Option<Vec<f64>> = pose
                .get_as_series(i)
                .map(|s| s.f64().unwrap().into_no_null_iter().collect());
            assert_eq!(got_pose, r.world_from_camera);
            assert_eq!(
                df.column("sim").unwrap().is_null().get(i),
                Some(r.sim.is_none())
            );
            assert_eq!(
                sim.field_by_name("rock_count")
                    .unwrap()
                    .u32()
                    .unwrap()
                    .get(i),
                r.sim.as_ref().map(|s| s.rock_count)
            );
            assert_eq!(
                sim.field_by_name("terrain").unwrap().str().unwrap().get(i),
                r.sim.as_ref().map(|s| s.terrain.as_str())
            );
            assert_eq!(
                df.column("augment_of").unwrap().is_null().get(i),
                Some(true)
            );
        }
        // The depth bytes decode as the schema says.
        let depth = df
            .column("depth_m")
            .unwrap()
            .binary()
            .unwrap()
            .get(0)
            .unwrap();
        let decoded =
            grasp_schema::decode_depth_m(depth, records[0].width_px, records[0].height_px).unwrap();
        assert_eq!(decoded[1], 0.75);
    }

    #[test]
    fn buffers_are_shared_not_copied() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scenes");
        let records: Vec<SceneRecord> = (0..3).map(|i| scene(i, true)).collect();
        let mut w = TableWriter::create(&path, Table::Scenes, WriteOptions::default()).unwrap();
        w.write_records(&records).unwrap();
        w.finish().unwrap();
        let batches = crate::read_batches(&path, Table::Scenes).unwrap();
        assert_eq!(batches.len(), 1);
        let batch = &batches[0];
        let df = to_polars(&batches).unwrap();

        // Primitive column: polars' values are the arrow buffer itself.
        let fx: &Float64Array = batch
            .column_by_name("fx")
            .unwrap()
            .as_primitive::<Float64Type>();
        let pl_fx = df.column("fx").unwrap().f64().unwrap();
        assert_eq!(pl_fx.chunks().len(), 1);
        assert_eq!(
            pl_fx.downcast_iter().next().unwrap().values().as_ptr(),
            fx.values().as_ptr()
        );

        // Fixed-size list: the child values buffer is shared.
        let pose = batch
            .column_by_name("world_from_camera")
            .unwrap()
            .as_fixed_size_list();
        let pose_values = pose.values().as_primitive::<Float64Type>();
        let pl_pose = df.column("world_from_camera").unwrap().array().unwrap();
        let pl_values = pl_pose
            .downcast_iter()
            .next()
            .unwrap()
            .values()
            .as_any()
            .downcast_ref::<polars_arrow::array::PrimitiveArray<f64>>()
            .unwrap();
        assert_eq!(pl_values.values().as_ptr(), pose_values.values().as_ptr());

        // Binary: polars makes views, but long values point into arrow's value bytes.
        let depth: &BinaryArray = batch.column_by_name("depth_m").unwrap().as_binary::<i32>();
        let pl_depth = df.column("depth_m").unwrap().binary().unwrap();
        for i in 0..records.len() {
            assert_eq!(pl_depth.get(i).unwrap().as_ptr(), depth.value(i).as_ptr());
        }
        // Also inside a struct (the PNG bytes).
        let rgb = batch.column_by_name("rgb").unwrap().as_struct();
        let rgb_bytes: &BinaryArray = rgb.column_by_name("bytes").unwrap().as_binary::<i32>();
        let pl_rgb = df
            .column("rgb")
            .unwrap()
            .struct_()
            .unwrap()
            .field_by_name("bytes")
            .unwrap();
        assert_eq!(
            pl_rgb.binary().unwrap().get(2).unwrap().as_ptr(),
            rgb_bytes.value(2).as_ptr()
        );

        // The buffers outlive the batches: polars holds arrow's references through the C
        // interface's release callback.
        let expected = records[2].depth_m.clone();
        drop(batches);
        assert_eq!(
            df.column("depth_m").unwrap().binary().unwrap().get(2),
            expected.as_deref()
        );
    }

    #[test]
    fn empty_inputs_and_mismatched_batches() {
        assert_eq!(to_polars(&[]).unwrap().width(), 0);

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grasps");
        TableWriter::create(&path, Table::Grasps, WriteOptions::default())
            .unwrap()
            .finish()
            .unwrap();
        let df = read_table_polars(&path, Table::Grasps).unwrap();
        assert_eq!(
            (df.height(), df.width()),
            (0, Table::Grasps.schema().fields().len())
        );

        let a = RecordBatch::try_new(
            Arc::new(Schema::new(vec![Field::new("x", DataType::Float64, false)])),
            vec![Arc::new(Float64Array::from(vec![1.0]))],
        )
        .unwrap();
        let b = RecordBatch::try_new(
            Arc::new(Schema::new(vec![Field::new("y", DataType::Float64, false)])),
            vec![Arc::new(Float64Array::from(vec![2.0]))],
        )
        .unwrap();
        let err = to_polars(&[a, b]).unwrap_err();
        assert!(
            matches!(err, PolarsInteropError::SchemaMismatch { batch: 1, .. }),
            "{err}"
        );

        let missing = read_table_polars(&dir.path().join("nope"), Table::Grasps).unwrap_err();
        assert!(
            matches!(
                missing,
                PolarsInteropError::Io(IoError::MissingTable { .. })
            ),
            "{missing}"
        );
    }
}
