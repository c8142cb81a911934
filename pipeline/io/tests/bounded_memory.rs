//! A 10,000-scene image table is written with bounded memory (peak RSS under 1 GiB) although
//! the data written is larger than that. Its own test binary, so no other test shares the
//! process's peak-RSS counter.

use grasp_io::{TableWriter, WriteOptions, row_count};
use grasp_schema::{Image, SceneRecord, Table};

fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn ten_thousand_scenes_stream_under_one_gib() {
    const SCENES: u32 = 10_000;
    const PAYLOAD: usize = 120 << 10; // 120 KiB per image: 1.2 GB in all.
    let dir = tempfile::tempdir().unwrap();
    let mut w = TableWriter::create(dir.path(), Table::Scenes, WriteOptions::default()).unwrap();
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
        summary.parts.len() >= 2,
        "1.2 GB should span several 512 MiB parts"
    );
    assert_eq!(row_count(dir.path()).unwrap(), u64::from(SCENES));
    if let Some(peak) = peak_rss_bytes() {
        assert!(peak < 1 << 30, "peak RSS {} MiB", peak >> 20);
        eprintln!(
            "peak RSS {} MiB for {} MB written",
            peak >> 20,
            (u64::from(SCENES) * PAYLOAD as u64) >> 20
        );
    }
}
