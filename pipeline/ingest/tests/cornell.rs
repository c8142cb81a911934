//! Cornell reader: the real samples (images and generated depth, no labels) and fixtures in the
//! original file formats (rectangles with a `NaN NaN` one, a truncated file, a PCD point cloud,
//! a background mapping).

use crate::common;

use std::f64::consts::FRAC_PI_2;
use std::path::Path;

use grasp_ingest::{Background, Format, IngestError, IngestOptions, cornell, ingest_all};
use grasp_schema::decode_depth_m;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/cornell");

fn wrap(t: f64) -> f64 {
    let mut t = t;
    while t >= FRAC_PI_2 {
        t -= std::f64::consts::PI;
    }
    while t < -FRAC_PI_2 {
        t += std::f64::consts::PI;
    }
    t
}

/// Fixture root: the committed text files plus generated 640×480 images (grey 100 background
/// with a red-brown box at cols 200..=400, rows 250..=360 for pcd0001), a background image, and
/// a corrupt `03/pcd0003r.png`.
fn fixture_root() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    common::copy_dir(Path::new(FIXTURES), dir.path());
    let object = |x: u32, y: u32| (200..=400).contains(&x) && (250..=360).contains(&y);
    common::write_rgb(&dir.path().join("01/pcd0001r.png"), 640, 480, |x, y| {
        if object(x, y) {
            [200, 60, 40]
        } else {
            [100, 100, 100]
        }
    });
    common::write_rgb(&dir.path().join("02/pcd0002r.png"), 640, 480, |_, _| {
        [1, 2, 3]
    });
    common::write_rgb(
        &dir.path().join("backgrounds/pcdb_0001.png"),
        640,
        480,
        |x, y| {
            // Sensor noise below the threshold.
            let n = ((x + y) % 7) as u8;
            [100 + n, 100 - n, 100]
        },
    );
    std::fs::create_dir_all(dir.path().join("03")).unwrap();
    std::fs::write(
        dir.path().join("03/pcd0003r.png"),
        b"\x89PNG\r\n\x1a\ntruncated",
    )
    .unwrap();
    dir
}

#[test]
fn real_samples_without_labels() {
    let Some(root) = common::sample_data("cornell") else {
        return;
    };
    let (items, summary) = ingest_all(Format::Cornell, &root, &IngestOptions::default()).unwrap();
    assert_eq!(summary.scenes, 2);
    assert_eq!(summary.grasps, 0);
    assert!(
        summary.skipped_items.is_empty(),
        "{:?}",
        summary.skipped_items
    );
    let paths: Vec<&str> = items.iter().map(|i| i.scene.source_path.as_str()).collect();
    assert_eq!(paths, ["01/pcd0100r.png", "images/pcd0460r.png"]);
    for item in &items {
        let s = &item.scene;
        assert_eq!((s.width_px, s.height_px), (640, 480));
        assert_eq!(s.source, "cornell");
        assert!(item.grasps.is_empty());
        // Original PNG bytes kept.
        let original = std::fs::read(root.join(&s.source_path)).unwrap();
        assert_eq!(s.rgb.bytes.as_deref(), Some(original.as_slice()));
        assert_eq!(s.rgb.path.as_deref(), Some(s.source_path.as_str()));
    }
    assert_eq!(items[0].scene.object_id, "pcd0100");
    assert_eq!(items[1].scene.object_id, "pcd0460");
    // pcd0100 has the generated depth tiff: range in metres, 0.033–2.03 m, no zeros.
    let s = &items[0].scene;
    assert_eq!(s.depth_kind.as_deref(), Some("range"));
    let depth = decode_depth_m(s.depth_m.as_ref().unwrap(), 640, 480).unwrap();
    let min = depth.iter().copied().fold(f32::INFINITY, f32::min);
    let max = depth.iter().copied().fold(0.0, f32::max);
    assert!((0.03..0.04).contains(&min), "min {min}");
    assert!((2.0..2.1).contains(&max), "max {max}");
    // pcd0460 (flat folder) has no depth.
    assert!(items[1].scene.depth_m.is_none());
    assert!(items[1].scene.depth_kind.is_none());

    // A parent root finds the same images with the same ids.
    let (again, _) = ingest_all(
        Format::Cornell,
        root.parent().unwrap(),
        &IngestOptions::default(),
    )
    .unwrap();
    let ids = |v: &[grasp_ingest::IngestItem]| {
        v.iter()
            .map(|i| i.scene.scene_id.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(ids(&items), ids(&again));
}

#[test]
fn fixtures_labels_pcd_and_errors() {
    let root = fixture_root();
    let (items, summary) =
        ingest_all(Format::Cornell, root.path(), &IngestOptions::default()).unwrap();
    assert_eq!(summary.scenes, 1, "{summary:?}");
    assert_eq!(summary.skipped_rectangles, 1, "the NaN rectangle");
    assert_eq!(
        summary.skipped_items.len(),
        2,
        "{:?}",
        summary.skipped_items
    );

    // Truncated rectangle file: 7 vertex lines, the incomplete rectangle starts at line 5.
    let trunc = &summary.skipped_items[0];
    assert!(trunc.path.ends_with("02/pcd0002cpos.txt"), "{trunc:?}");
    assert_eq!(trunc.line, Some(5));
    assert!(trunc.reason.contains("pcd0002cpos.txt"), "{}", trunc.reason);
    assert!(trunc.reason.contains("line 5"), "{}", trunc.reason);
    assert!(
        trunc.reason.contains("not a multiple of 4"),
        "{}",
        trunc.reason
    );
    // Corrupt image.
    let bad = &summary.skipped_items[1];
    assert!(bad.path.ends_with("03/pcd0003r.png"), "{bad:?}");
    assert!(bad.reason.contains("pcd0003r.png"), "{}", bad.reason);

    let item = &items[0];
    assert_eq!(item.scene.object_id, "pcd0001");
    assert_eq!(item.scene.source_path, "01/pcd0001r.png");
    // cpos (2 good of 3) then cneg (1).
    assert_eq!(item.grasps.len(), 3);
    let success: Vec<bool> = item.grasps.iter().map(|g| g.success).collect();
    assert_eq!(success, [true, true, false]);
    assert!(
        item.grasps
            .iter()
            .all(|g| g.label_source == "human" && g.score.is_none())
    );
    let idx: Vec<u32> = item.grasps.iter().map(|g| g.grasp_index).collect();
    assert_eq!(idx, [0, 1, 2]);

    // First cpos rectangle by hand: 253 319.7 / 309 324 / 307 350 / 251 345.7.
    let g = &item.grasps[0];
    let (x, y) = (
        (253.0 + 309.0 + 307.0 + 251.0) / 4.0,
        (319.7 + 324.0 + 350.0 + 345.7) / 4.0,
    );
    let width = ((309.0f64 - 253.0).powi(2) + (324.0f64 - 319.7).powi(2)).sqrt();
    let jaw = ((307.0f64 - 309.0).powi(2) + (350.0f64 - 324.0).powi(2)).sqrt();
    let theta = (-(324.0f64 - 319.7)).atan2(309.0 - 253.0);
    assert!((g.x_px - x).abs() < 1e-9 && (g.y_px - y).abs() < 1e-9);
    assert!(
        (g.width_px - width).abs() < 1e-9,
        "{} vs {width}",
        g.width_px
    );
    assert!((g.jaw_px - jaw).abs() < 1e-9);
    assert!((g.theta_rad - theta).abs() < 1e-12);
    assert!(
        theta < 0.0,
        "edge goes down-right on screen: clockwise, negative"
    );
    // Third rectangle of the file (second kept): 280 300 / 290 270 / 310 276.666 / 300 306.666,
    // opening axis up-right on screen, θ = atan2(30, 10) ≈ +71.6°.
    let g = &item.grasps[1];
    assert!((g.theta_rad - wrap(30f64.atan2(10.0))).abs() < 1e-12);
    assert!((g.width_px - 1000f64.sqrt()).abs() < 1e-9);
    // The cneg rectangle: axis-aligned, 60 wide, jaw 20, centre (230, 210).
    let g = &item.grasps[2];
    assert_eq!(
        (g.x_px, g.y_px, g.width_px, g.jaw_px, g.theta_rad),
        (230.0, 210.0, 60.0, 20.0, 0.0)
    );

    // Depth from the PCD point cloud (no tiff): range / 1000 at row = index / 640,
    // col = index % 640; holes and the NaN point are 0.
    let s = &item.scene;
    assert_eq!(s.depth_kind.as_deref(), Some("range"));
    let depth = decode_depth_m(s.depth_m.as_ref().unwrap(), 640, 480).unwrap();
    let at = |row: usize, col: usize| depth[row * 640 + col];
    assert_eq!(at(0, 0), 1.0);
    assert_eq!(at(1, 1), 1.3);
    assert_eq!(at(479, 639), 1.0);
    assert_eq!(at(0, 5), 0.0, "NaN point");
    let r = ((120.5f64).powi(2) + 210.25f64.powi(2) + 1480.75f64.powi(2)).sqrt() / 1000.0;
    assert_eq!(at(335, 40), r as f32);
    assert_eq!(at(300, 280), 1.234);
    assert_eq!(depth.iter().filter(|&&d| d != 0.0).count(), 5);
    assert!(s.mask.is_none(), "no mask without background removal");
}

#[test]
fn fixtures_background_removal() {
    let root = fixture_root();
    let options = IngestOptions {
        background: Background::Remove,
        ..IngestOptions::default()
    };
    let (items, summary) = ingest_all(Format::Cornell, root.path(), &options).unwrap();
    assert_eq!(items.len(), 1);
    assert!(summary.warnings.is_empty(), "{:?}", summary.warnings);
    let s = &items[0].scene;
    let mask = image::load_from_memory(s.mask.as_ref().unwrap().bytes.as_ref().unwrap())
        .unwrap()
        .into_luma8();
    assert_eq!(
        s.mask.as_ref().unwrap().path.as_deref(),
        Some("backgrounds/pcdb_0001.png")
    );
    let rgb = image::load_from_memory(s.rgb.bytes.as_ref().unwrap())
        .unwrap()
        .into_rgb8();
    for (x, y, m) in mask.enumerate_pixels() {
        let object = (200..=400).contains(&x) && (250..=360).contains(&y);
        assert_eq!(m.0[0], if object { 255 } else { 0 }, "mask at {x},{y}");
        let px = rgb.get_pixel(x, y).0;
        assert_eq!(px, if object { [200, 60, 40] } else { [0, 0, 0] });
    }
    let depth = decode_depth_m(s.depth_m.as_ref().unwrap(), 640, 480).unwrap();
    assert_eq!(
        depth.iter().filter(|&&d| d != 0.0).count(),
        1,
        "only the object point stays"
    );
    assert_eq!(depth[300 * 640 + 280], 1.234);
}

#[test]
fn background_mapping_parser() {
    let p = Path::new("backgroundMapping.txt");
    let m =
        cornell::parse_background_mapping(p, "pcd0100r.png pcdb_0002.png\n\npcd0101 pcdb_0002\n")
            .unwrap();
    assert_eq!(
        m,
        [
            ("pcd0100".to_owned(), "pcdb_0002.png".to_owned()),
            ("pcd0101".to_owned(), "pcdb_0002".to_owned())
        ]
    );
    let err = cornell::parse_background_mapping(p, "pcd0100 a b\n").unwrap_err();
    assert_eq!(err.line(), Some(1));
}

#[test]
fn malformed_vertex_line_names_file_and_line() {
    let p = Path::new("/data/01/pcd0007cpos.txt");
    let err = cornell::parse_rectangles(p, "1 2\n3 4\n5 x\n7 8\n").unwrap_err();
    assert!(matches!(err, IngestError::Line { line: 3, .. }), "{err}");
    assert!(err.to_string().contains("pcd0007cpos.txt"), "{err}");
}

#[test]
fn missing_and_empty_roots() {
    let err = ingest_all(
        Format::Cornell,
        Path::new("/nonexistent/cornell"),
        &IngestOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, IngestError::MissingRoot { .. }), "{err}");
    let empty = tempfile::tempdir().unwrap();
    let err = ingest_all(Format::Cornell, empty.path(), &IngestOptions::default()).unwrap_err();
    assert!(matches!(err, IngestError::NoItems { .. }), "{err}");
}
