//! An image table is written with bounded memory: peak RSS stays under 96 MiB (a few row groups)
//! while 350 MB are written, held by the writer's row-group and part limits. The limits are scaled down (16 MiB row groups,
//! 96 MiB parts) so that 350 MB shows what the defaults (64 MiB, 512 MiB) do for gigabytes without
//! filling a CI disk: writing 1.2 GB here once ran a CI machine out of space. Its own test binary,
//! so no other test shares the process's peak-RSS counter.

use grasp_io::{TableWriter, WriteOptions, row_count};
use grasp_schema::{Image, SceneRecord, Table};

fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn image_tables_stream_in_bounded_memory() {
    const SCENES: u32 = 3_000;
    const PAYLOAD: usize = 120 << 10; // 120 KiB per image: 369 MB in all.
    let dir = tempfile::tempdir().unwrap();
    let options = WriteOptions {
        row_group_bytes: 16 << 20,
        part_bytes: 96 << 20,
        ..WriteOptions::default()
    };
    let mut w = TableWriter::create(dir.path(), Table::Scenes, options).unwrap();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    for i in 0..SCENES {
        // Incompressible bytes, so compression cannot hide a buffering bug.
        let mut bytes = vec![0u8; PAYLOAD];
        for chunk in bytes.chunks_exact_mut(8) {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            chunk.copy_from_slice(&state.to_le_bytes());
        }
        let row = SceneRecord::new(
            format!("{i:08}"),
            "sim".into(),
            "o".into(),
            (1, 1),
            Image::png(bytes, None),
            "test".into(),
        );
        w.write_records(&[row]).unwrap();
    }
    let summary = w.finish().unwrap();
    assert_eq!(summary.rows, u64::from(SCENES));
    assert!(
        summary.parts.len() >= 3,
        "369 MB should span several 96 MiB parts"
    );
    assert_eq!(row_count(dir.path()).unwrap(), u64::from(SCENES));
    if let Some(peak) = peak_rss_bytes() {
        assert!(peak < 96 << 20, "peak RSS {} MiB", peak >> 20);
        eprintln!(
            "peak RSS {} MiB for {} MB written",
            peak >> 20,
            (u64::from(SCENES) * PAYLOAD as u64) >> 20
        );
    }
}
