//! GraspNet reader: the real graspnet-baseline example frame (flat layout) and a generated
//! fixture in the original `scene_XXXX/realsense/{rgb,depth,label,meta,rect}` layout.

use crate::common;

use std::path::Path;

use common::MatData;
use grasp_ingest::{Background, ColorSpace, Format, IngestOptions, graspnet, ingest_all};
use grasp_schema::decode_depth_m;
use ndarray::{Array2, Array3};

#[test]
fn real_example_frame() {
    let Some(root) = common::sample_data("graspnet/doc/example_data") else {
        return;
    };
    let (items, summary) = ingest_all(Format::GraspNet, &root, &IngestOptions::default()).unwrap();
    assert_eq!(summary.scenes, 1);
    assert_eq!(summary.grasps, 0);
    assert!(
        summary.skipped_items.is_empty(),
        "{:?}",
        summary.skipped_items
    );
    let s = &items[0].scene;
    assert_eq!(s.source, "graspnet");
    assert_eq!((s.width_px, s.height_px), (1280, 720));
    assert_eq!(s.object_id, "example_data");
    assert_eq!(s.source_path, "example_data/color.png");
    assert_eq!(s.depth_kind.as_deref(), Some("camera_z"));
    let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-3;
    assert!(
        close(s.fx, 631.549) && close(s.fy, 631.208),
        "{:?} {:?}",
        s.fx,
        s.fy
    );
    assert!(
        close(s.cx, 638.435) && close(s.cy, 366.499),
        "{:?} {:?}",
        s.cx,
        s.cy
    );
    assert!(s.world_from_camera.is_none());
    assert_eq!(
        s.rgb.bytes.as_deref(),
        Some(std::fs::read(root.join("color.png")).unwrap().as_slice())
    );

    // Depth metres = raw uint16 / factor_depth (1000).
    let raw = image::open(root.join("depth.png")).unwrap().into_luma16();
    let depth = decode_depth_m(s.depth_m.as_ref().unwrap(), 1280, 720).unwrap();
    let mut checked = 0;
    for (i, p) in raw.pixels().enumerate() {
        assert_eq!(depth[i], (f64::from(p.0[0]) / 1000.0) as f32);
        checked += usize::from(p.0[0] > 0);
    }
    assert!(checked > 500_000, "{checked} valid depth pixels");

    // The 1-bit workspace mask is stored as 8-bit grey 0/255.
    let mask = s.mask.as_ref().unwrap();
    assert_eq!(
        mask.path.as_deref(),
        Some("example_data/workspace_mask.png")
    );
    let m = image::load_from_memory(mask.bytes.as_ref().unwrap()).unwrap();
    assert!(matches!(m, image::DynamicImage::ImageLuma8(_)));
    let m = m.into_luma8();
    let ws = image::open(root.join("workspace_mask.png"))
        .unwrap()
        .into_luma8();
    let inside = m.pixels().filter(|p| p.0[0] == 255).count();
    assert!(m.pixels().all(|p| p.0[0] == 0 || p.0[0] == 255));
    assert_eq!(inside, ws.pixels().filter(|p| p.0[0] > 0).count());
    assert!(inside > 10_000 && inside < 1280 * 720);

    // From a parent root: the same scene.
    let parent = root.parent().unwrap().parent().unwrap();
    let (again, _) = ingest_all(Format::GraspNet, parent, &IngestOptions::default()).unwrap();
    assert_eq!(again.len(), 1);
    assert_eq!(again[0].scene.scene_id, s.scene_id);
}

#[test]
fn real_meta_mat() {
    let Some(root) = common::sample_data("graspnet/doc/example_data") else {
        return;
    };
    let meta = graspnet::read_meta(&root.join("meta.mat")).unwrap();
    assert_eq!(meta.factor_depth, 1000.0);
    assert_eq!(meta.cls_indexes, [1, 3, 6, 9, 23, 27, 52, 62, 39]);
    let [fx, fy, cx, cy] = meta.intrinsics.unwrap();
    assert!((fx - 631.549).abs() < 1e-3 && (fy - 631.208).abs() < 1e-3);
    assert!((cx - 638.435).abs() < 1e-3 && (cy - 366.499).abs() < 1e-3);
}

const W: u32 = 64;
const H: u32 = 48;

/// Object with label 2 (GraspNet object id 1): cols 10..20, rows 10..20.
/// Object with label 10 (object id 9): cols 40..60, rows 20..40.
fn label(x: u32, y: u32) -> u8 {
    if (10..20).contains(&x) && (10..20).contains(&y) {
        2
    } else if (40..60).contains(&x) && (20..40).contains(&y) {
        10
    } else {
        0
    }
}

/// `scenes/scene_0003/realsense/` with frame 0000 (label, meta, rect) and frame 0001 (rect
/// only; no label, no meta: camK.npy and factor 1000).
fn fixture() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let cam = dir.path().join("scenes/scene_0003/realsense");
    for stem in ["0000", "0001"] {
        common::write_rgb(&cam.join(format!("rgb/{stem}.png")), W, H, |x, y| {
            [x as u8 * 3, y as u8 * 5, 77]
        });
        common::write_l16(&cam.join(format!("depth/{stem}.png")), W, H, |x, y| {
            if x == 0 { 0 } else { 500 + (x + y) as u16 }
        });
    }
    common::write_l8(&cam.join("label/0000.png"), W, H, label);
    common::write_mat(
        &cam.join("meta/0000.mat"),
        &[
            ("cls_indexes", &[1, 2], MatData::Int64(vec![2, 10])),
            // Column-major [[600, 0, 32], [0, 610, 24], [0, 0, 1]].
            (
                "intrinsic_matrix",
                &[3, 3],
                MatData::Double(vec![600.0, 0.0, 0.0, 0.0, 610.0, 0.0, 32.0, 24.0, 1.0]),
            ),
            ("factor_depth", &[1, 1], MatData::Double(vec![2000.0])),
        ],
    );
    let rect = Array2::from_shape_vec(
        (5, 7),
        vec![
            15.0f32,
            15.0,
            18.0,
            11.0,
            6.0,
            0.9,
            1.0, // object 1, axis (3, −4): width 10
            14.0,
            16.0,
            14.0,
            20.0,
            5.0,
            0.5,
            9.0, // object 9: axis (0, 4), width 8
            50.0,
            30.0,
            45.0,
            30.0,
            7.0,
            0.7,
            9.0, // object 9: axis (−5, 0), width 10
            30.0,
            30.0,
            31.0,
            30.0,
            2.0,
            0.1,
            5.0, // object 5: not in the frame
            f32::NAN,
            30.0,
            31.0,
            30.0,
            2.0,
            0.1,
            1.0, // NaN
        ],
    )
    .unwrap();
    std::fs::create_dir_all(cam.join("rect")).unwrap();
    ndarray_npy::write_npy(cam.join("rect/0000.npy"), &rect).unwrap();
    ndarray_npy::write_npy(
        cam.join("rect/0001.npy"),
        &rect.slice(ndarray::s![..2, ..]).to_owned(),
    )
    .unwrap();
    let camk = ndarray::arr2(&[[500.0f64, 0.0, 31.5], [0.0, 501.0, 23.5], [0.0, 0.0, 1.0]]);
    ndarray_npy::write_npy(cam.join("camK.npy"), &camk).unwrap();
    let mut poses = Array3::<f32>::zeros((2, 4, 4));
    for f in 0..2 {
        for i in 0..4 {
            poses[[f, i, i]] = 1.0;
        }
        poses[[f, 0, 3]] = 0.1 * (f as f32 + 1.0);
    }
    ndarray_npy::write_npy(cam.join("camera_poses.npy"), &poses).unwrap();
    let table = ndarray::arr2(&[
        [0.0f32, -1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.5],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    ndarray_npy::write_npy(cam.join("cam0_wrt_table.npy"), &table).unwrap();
    dir
}

#[test]
fn fixture_per_object_scenes_and_rect_assignment() {
    let dir = fixture();
    let (items, summary) =
        ingest_all(Format::GraspNet, dir.path(), &IngestOptions::default()).unwrap();
    assert!(
        summary.skipped_items.is_empty(),
        "{:?}",
        summary.skipped_items
    );
    // Frame 0000: two object scenes (objects 1 and 9); frame 0001: one frame scene.
    assert_eq!(summary.scenes, 3);
    // Frame 0000 drops the object-5 row and the NaN row.
    assert_eq!(summary.skipped_rectangles, 2);
    assert_eq!(summary.grasps, 3 + 2);
    let objects: Vec<&str> = items.iter().map(|i| i.scene.object_id.as_str()).collect();
    assert_eq!(objects, ["001", "009", "scene_0003/realsense/0001"]);
    for item in &items[..2] {
        assert_eq!(item.scene.source_path, "scene_0003/realsense/rgb/0000.png");
    }
    assert_ne!(items[0].scene.scene_id, items[1].scene.scene_id);

    // Object 1: mask = its pixels; one rectangle, by hand: centre (15, 15), open (18, 11).
    let a = &items[0];
    let mask = image::load_from_memory(a.scene.mask.as_ref().unwrap().bytes.as_ref().unwrap())
        .unwrap()
        .into_luma8();
    for (x, y, p) in mask.enumerate_pixels() {
        assert_eq!(p.0[0], if label(x, y) == 2 { 255 } else { 0 });
    }
    assert_eq!(
        a.scene.mask.as_ref().unwrap().path.as_deref(),
        Some("scene_0003/realsense/label/0000.png")
    );
    assert_eq!(a.grasps.len(), 1);
    let g = &a.grasps[0];
    assert_eq!(
        (g.x_px, g.y_px, g.width_px, g.jaw_px),
        (15.0, 15.0, 10.0, 6.0)
    );
    assert!(
        (g.theta_rad - 4f64.atan2(3.0)).abs() < 1e-12,
        "axis up-right on screen"
    );
    assert!((g.score.unwrap() - 0.9).abs() < 1e-6);
    assert!(g.success && g.label_source == "dataset");

    // Object 9: two rectangles in file order: a vertical axis (θ = −π/2) and a horizontal one.
    let b = &items[1];
    assert_eq!(b.grasps.len(), 2);
    assert_eq!(
        (b.grasps[0].width_px, b.grasps[0].theta_rad),
        (8.0, -std::f64::consts::FRAC_PI_2)
    );
    assert_eq!((b.grasps[1].width_px, b.grasps[1].theta_rad), (10.0, 0.0));
    assert_eq!(
        b.grasps.iter().map(|g| g.grasp_index).collect::<Vec<_>>(),
        [0, 1]
    );

    // Meta: intrinsics and factor_depth 2000; full frame depth with Background::Include.
    let s = &a.scene;
    assert_eq!(
        (s.fx, s.fy, s.cx, s.cy),
        (Some(600.0), Some(610.0), Some(32.0), Some(24.0))
    );
    let depth = decode_depth_m(s.depth_m.as_ref().unwrap(), W, H).unwrap();
    assert_eq!(depth[0], 0.0);
    assert_eq!(depth[(5 * W + 7) as usize], (512.0f64 / 2000.0) as f32);
    // world_from_camera = cam0_wrt_table · camera_poses[0]: translation (0, 0.1, 0.5).
    let m = s.world_from_camera.as_ref().unwrap();
    let expect = [
        0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.1, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 1.0,
    ];
    assert!(
        m.iter().zip(expect).all(|(a, b)| (a - b).abs() < 1e-6),
        "{m:?}"
    );

    // Frame 0001: no label → one scene with every rectangle, camK intrinsics, factor 1000.
    let c = &items[2];
    assert!(c.scene.mask.is_none());
    assert_eq!(c.grasps.len(), 2);
    assert_eq!((c.scene.fx, c.scene.cy), (Some(500.0), Some(23.5)));
    let depth = decode_depth_m(c.scene.depth_m.as_ref().unwrap(), W, H).unwrap();
    assert_eq!(depth[(5 * W + 7) as usize], 0.512);
    let m = c.scene.world_from_camera.as_ref().unwrap();
    assert!((m[7] - 0.2).abs() < 1e-6, "second pose: {m:?}");

    // The root may be the parent of `scenes/` or `scenes/` itself: same ids.
    let (again, _) = ingest_all(
        Format::GraspNet,
        &dir.path().join("scenes"),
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
fn fixture_background_removal() {
    let dir = fixture();
    let options = IngestOptions {
        background: Background::Remove,
        color_space: ColorSpace::Hsv,
        ..IngestOptions::default()
    };
    let (items, summary) = ingest_all(Format::GraspNet, dir.path(), &options).unwrap();
    assert_eq!(
        summary.warnings.len(),
        1,
        "frame 0001 has no label: {:?}",
        summary.warnings
    );
    let s = &items[1].scene;
    assert_eq!(s.object_id, "009");
    let rgb = image::load_from_memory(s.rgb.bytes.as_ref().unwrap())
        .unwrap()
        .into_rgb8();
    let depth = decode_depth_m(s.depth_m.as_ref().unwrap(), W, H).unwrap();
    for (x, y, p) in rgb.enumerate_pixels() {
        let i = (y * W + x) as usize;
        if label(x, y) == 10 {
            assert_eq!(
                p.0,
                grasp_ingest::color::rgb_to_hsv([x as u8 * 3, y as u8 * 5, 77])
            );
            assert!(depth[i] > 0.0);
        } else {
            assert_eq!(p.0, [0, 0, 0], "at {x},{y}");
            assert_eq!(depth[i], 0.0);
        }
    }
}

#[test]
fn bad_rect_file_skips_the_frame() {
    let dir = fixture();
    let rect = dir.path().join("scenes/scene_0003/realsense/rect/0001.npy");
    ndarray_npy::write_npy(&rect, &Array2::<f32>::zeros((2, 5))).unwrap();
    let (items, summary) =
        ingest_all(Format::GraspNet, dir.path(), &IngestOptions::default()).unwrap();
    assert_eq!(items.len(), 2);
    assert_eq!(summary.skipped_items.len(), 1);
    assert!(
        summary.skipped_items[0].reason.contains("0001.npy"),
        "{:?}",
        summary.skipped_items
    );
    assert!(summary.skipped_items[0].reason.contains("N×7"));
}

#[test]
fn rect_reader_handles_f64() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("r.npy");
    ndarray_npy::write_npy(
        &p,
        &ndarray::arr2(&[[1.0f64, 2.0, 4.0, 2.0, 3.0, 0.5, 7.0]]),
    )
    .unwrap();
    let rows = graspnet::read_rect_npy(&p).unwrap();
    let (r, score, object) = rows[0].unwrap();
    assert_eq!(
        (
            r.x_px,
            r.y_px,
            r.width_px,
            r.jaw_px,
            r.theta_rad,
            score,
            object
        ),
        (1.0, 2.0, 6.0, 3.0, 0.0, 0.5, 7.0)
    );
    assert!(graspnet::read_meta(Path::new("/nonexistent/meta.mat")).is_err());
}
