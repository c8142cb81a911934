//! Table round trips, multi-part layout, crash leftovers and schema errors.

use std::fs;

use parquet::file::reader::FileReader;

use crate::records;

use records::grasp;

use grasp_io::{TableReader, TableWriter, WriteOptions, list_parts, read_records, row_count};
use grasp_schema::{GraspRecord, Image, SceneRecord, Table, content_id, encode_depth_m};

/// Incompressible bytes, so part sizes are predictable.
fn noise(len: usize, mut state: u64) -> Vec<u8> {
    (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state as u8
        })
        .collect()
}

fn scene(i: u32, payload: usize) -> SceneRecord {
    SceneRecord {
        scene_id: content_id(&[&i.to_le_bytes()]),
        source: "sim".into(),
        object_id: format!("o{}", i % 7),
        width_px: 4,
        height_px: 2,
        rgb: Image::png(noise(payload, u64::from(i) + 1), None),
        mask: None,
        depth_m: Some(encode_depth_m(&[1.0; 8])),
        depth_kind: Some("camera_z".into()),
        fx: None,
        fy: None,
        cx: None,
        cy: None,
        world_from_camera: None,
        source_path: "test".into(),
        sim: None,
        augment_of: None,
        augment_params: None,
    }
}

#[test]
fn grasps_round_trip_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let rows: Vec<_> = (0..1000).map(grasp).collect();
    let mut w = TableWriter::create(
        dir.path().join("grasps"),
        Table::Grasps,
        WriteOptions::default(),
    )
    .unwrap();
    for chunk in rows.chunks(128) {
        w.write_records(chunk).unwrap();
    }
    let summary = w.finish().unwrap();
    assert_eq!(summary.rows, 1000);
    assert_eq!(summary.parts.len(), 1);
    let back: Vec<GraspRecord> = read_records(&dir.path().join("grasps")).unwrap();
    assert_eq!(back, rows);
    assert_eq!(row_count(&dir.path().join("grasps")).unwrap(), 1000);
}

#[test]
fn parts_rotate_and_metadata_carries_the_version() {
    let dir = tempfile::tempdir().unwrap();
    let opts = WriteOptions {
        row_group_bytes: 64 << 10,
        part_bytes: 256 << 10,
        ..WriteOptions::default()
    };
    let mut w = TableWriter::create(dir.path(), Table::Scenes, opts).unwrap();
    let rows: Vec<_> = (0..40).map(|i| scene(i, 50_000)).collect();
    for r in &rows {
        w.write_records(std::slice::from_ref(r)).unwrap();
    }
    let summary = w.finish().unwrap();
    assert!(summary.parts.len() > 2, "{:?}", summary.parts);
    let back: Vec<SceneRecord> = read_records(dir.path()).unwrap();
    assert_eq!(back, rows);

    let file = fs::File::open(&summary.parts[0]).unwrap();
    let reader = parquet::file::serialized_reader::SerializedFileReader::new(file).unwrap();
    let kv = reader
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .unwrap()
        .clone();
    let get = |k: &str| kv.iter().find(|e| e.key == k).and_then(|e| e.value.clone());
    assert_eq!(get("grasp.schema_version").as_deref(), Some("1"));
    assert_eq!(get("grasp.table").as_deref(), Some("scenes"));
    assert!(reader.metadata().num_row_groups() >= 1);
}

#[test]
fn empty_table_has_a_schema_on_disk() {
    let dir = tempfile::tempdir().unwrap();
    let w = TableWriter::create(dir.path(), Table::Grasps, WriteOptions::default()).unwrap();
    let summary = w.finish().unwrap();
    assert_eq!(summary.rows, 0);
    assert_eq!(list_parts(dir.path()).unwrap().len(), 1);
    assert!(read_records::<GraspRecord>(dir.path()).unwrap().is_empty());
}

#[test]
fn abandoned_writer_leaves_nothing_that_looks_complete() {
    let dir = tempfile::tempdir().unwrap();
    {
        let mut w =
            TableWriter::create(dir.path(), Table::Grasps, WriteOptions::default()).unwrap();
        w.write_records(&[grasp(1)]).unwrap();
        // Dropped without finish(): a crash or an error upstream.
    }
    assert!(list_parts(dir.path()).unwrap().is_empty());
    // A temp file a killed process left behind is ignored by readers.
    fs::write(dir.path().join(".part-00000.parquet.123.tmp"), b"garbage").unwrap();
    assert!(list_parts(dir.path()).unwrap().is_empty());
}

#[test]
fn wrong_table_names_the_file_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = TableWriter::create(dir.path(), Table::Grasps, WriteOptions::default()).unwrap();
    w.write_records(&[grasp(1)]).unwrap();
    let part = w.finish().unwrap().parts.remove(0);
    let err = TableReader::open(dir.path(), Table::Scenes, 10)
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err();
    // The file in the message, the column in its cause: each once.
    let msg = grasp_schema::error::chain(&err).to_string();
    assert_eq!(msg.matches(&part.display().to_string()).count(), 1, "{msg}");
    assert_eq!(
        msg.matches("column `source` is missing").count(),
        1,
        "{msg}"
    );
}

#[test]
fn corrupt_part_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("part-00000.parquet"), b"not parquet at all").unwrap();
    let err = TableReader::open(dir.path(), Table::Grasps, 10)
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err();
    assert!(err.to_string().contains("part-00000.parquet"), "{err}");
}

#[test]
fn missing_table_folder_is_named() {
    let err = TableReader::open(
        std::path::Path::new("/nonexistent/grasps"),
        Table::Grasps,
        10,
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "table folder /nonexistent/grasps does not exist"
    );
}
