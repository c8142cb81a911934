//! Bad input never panics (issue 15, part 7): a table folder holding a truncated, mutated or
//! random part file (see `tests/support/fuzz.rs`) reads, or fails with an error naming the
//! part, never panics; whatever the part holds, the reader's batches are the table's schema.
//! Seeds: parts written by [`TableWriter`] (a `grasps` part, and a `scenes` part with images
//! and depth), beside an intact second part.

#[path = "support/fuzz.rs"]
mod fuzz_support;
use crate::records;

use std::fs;
use std::path::Path;

use fuzz_support::Target;
use grasp_io::{TableWriter, WriteOptions, read_batches, read_records, row_count};
use grasp_schema::{GraspRecord, Image, SceneRecord, content_id, encode_depth_m};
use records::grasp;

fn scene(i: u32) -> SceneRecord {
    SceneRecord {
        scene_id: content_id(&[&i.to_le_bytes()]),
        source: "jacquard".into(),
        object_id: format!("o{}", i % 3),
        width_px: 4,
        height_px: 2,
        rgb: Image::png(vec![i as u8; 40], Some(format!("o/{i}_RGB.png"))),
        mask: None,
        depth_m: Some(encode_depth_m(&[1.0 + i as f32; 8])),
        depth_kind: Some("camera_z".into()),
        fx: Some(600.0),
        fy: None,
        cx: None,
        cy: None,
        world_from_camera: None,
        source_path: format!("o/{i}_RGB.png"),
        sim: None,
        augment_of: None,
        augment_params: None,
    }
}

/// The bytes of one part holding `rows`.
fn part<R: grasp_schema::Record>(rows: &[R]) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let mut w = TableWriter::create(dir.path(), R::TABLE, WriteOptions::default()).unwrap();
    w.write_records(rows).unwrap();
    let summary = w.finish().unwrap();
    assert_eq!(summary.parts.len(), 1);
    fs::read(&summary.parts[0]).unwrap()
}

/// Everything a stage does with an input table: the row count from the footers, every batch
/// (validated), and the records.
fn read_table<R: grasp_schema::Record>(dir: &Path) -> Result<(), String> {
    let e = |e: grasp_io::IoError| e.to_string();
    row_count(dir).map_err(e)?;
    for batch in read_batches(dir, R::TABLE).map_err(e)? {
        assert_eq!(
            batch.schema(),
            R::TABLE.schema(),
            "a batch of another schema"
        );
    }
    read_records::<R>(dir).map_err(e)?;
    Ok(())
}

/// `<table>/part-00000.parquet` (fuzzed) and an intact `<table>/part-00001.parquet`.
fn grasps() -> Target {
    let rows: Vec<GraspRecord> = (0..40).map(grasp).collect();
    Target::new("parquet grasps part", |dir, _| {
        read_table::<GraspRecord>(&dir.join("grasps"))
    })
    .file("grasps/part-00001.parquet", &part(&rows[20..]))
    .seed("grasps/part-00000.parquet", part(&rows[..20]))
}

fn scenes() -> Target {
    let rows: Vec<SceneRecord> = (0..6).map(scene).collect();
    Target::new("parquet scenes part", |dir, _| {
        read_table::<SceneRecord>(&dir.join("scenes"))
    })
    .file("scenes/part-00001.parquet", &part(&rows[3..]))
    .seed("scenes/part-00000.parquet", part(&rows[..3]))
}

#[test]
fn fuzz_grasps_part() {
    grasps().fuzz(256);
}

#[test]
fn fuzz_scenes_part() {
    scenes().fuzz(256);
}

/// The seeds read as they are.
#[test]
fn seeds_read() {
    grasps().seeds_read();
    scenes().seeds_read();
}
