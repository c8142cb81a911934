//! Jacquard reader on the official sample set (18 views of 4 objects).

use crate::common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use grasp_ingest::{
    Background, ColorSpace, Format, IngestItem, IngestOptions, JacquardDepth, color, ingest,
    ingest_all,
};
use grasp_schema::decode_depth_m;

fn samples() -> Option<PathBuf> {
    common::sample_data("jacquard/Jacquard_Samples/Samples")
}

fn load(root: &Path, options: &IngestOptions) -> Vec<IngestItem> {
    let (items, summary) = ingest_all(Format::Jacquard, root, options).unwrap();
    assert!(
        summary.skipped_items.is_empty(),
        "{:?}",
        summary.skipped_items
    );
    assert_eq!(summary.skipped_rectangles, 0);
    items
}

fn wrap(t: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let mut t = t;
    while t >= FRAC_PI_2 {
        t -= PI;
    }
    while t < -FRAC_PI_2 {
        t += PI;
    }
    t
}

#[test]
fn counts_ids_and_bytes() {
    let Some(root) = samples() else { return };
    let items = load(&root, &IngestOptions::default());
    assert_eq!(items.len(), 18);
    let mut per_object: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for item in &items {
        let e = per_object.entry(item.scene.object_id.as_str()).or_default();
        e.0 += 1;
        e.1 += item.grasps.len();
    }
    let expected: BTreeMap<&str, (usize, usize)> = [
        ("1a9fa4c269cfcc1b738e43095496b061", (5, 624)),
        ("1d7830c5d0322518d95aa859a460a9ec", (3, 137)),
        ("2206259551e94d263321831d2245cf06", (5, 846)),
        ("357e8e4114ebc429e1720743367d35c4", (5, 565)),
    ]
    .into();
    assert_eq!(per_object, expected);
    assert_eq!(items.iter().map(|i| i.grasps.len()).sum::<usize>(), 2172);

    let ids: std::collections::HashSet<&str> =
        items.iter().map(|i| i.scene.scene_id.as_str()).collect();
    assert_eq!(ids.len(), 18, "scene ids are unique");
    for item in &items {
        let s = &item.scene;
        assert_eq!(s.source, "jacquard");
        assert_eq!((s.width_px, s.height_px), (1024, 1024));
        assert!(
            s.source_path.starts_with(&format!("{}/", s.object_id)),
            "{}",
            s.source_path
        );
        assert!(s.source_path.ends_with("_RGB.png"));
        // Original bytes of the RGB and the (8-bit grey) mask.
        let rgb = std::fs::read(root.join(&s.source_path)).unwrap();
        assert_eq!(s.rgb.bytes.as_deref(), Some(rgb.as_slice()));
        let mask = s.mask.as_ref().unwrap();
        let mask_file = std::fs::read(root.join(mask.path.as_ref().unwrap())).unwrap();
        assert_eq!(mask.bytes.as_deref(), Some(mask_file.as_slice()));
        assert!(
            item.grasps
                .iter()
                .all(|g| g.success && g.label_source == "dataset")
        );
        assert!(
            item.grasps
                .iter()
                .enumerate()
                .all(|(i, g)| g.grasp_index as usize == i && g.scene_id == s.scene_id)
        );
        assert!(item.grasps.iter().all(|g| {
            (-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2).contains(&g.theta_rad)
        }));
    }
    // Views sorted by object folder then view index.
    let first: Vec<&str> = items[..5]
        .iter()
        .map(|i| i.scene.source_path.as_str())
        .collect();
    assert_eq!(
        first[0],
        "1a9fa4c269cfcc1b738e43095496b061/0_1a9fa4c269cfcc1b738e43095496b061_RGB.png"
    );
    assert_eq!(
        first[4],
        "1a9fa4c269cfcc1b738e43095496b061/4_1a9fa4c269cfcc1b738e43095496b061_RGB.png"
    );

    // A parent root finds the same views with the same ids.
    let parent = root.parent().unwrap().parent().unwrap();
    let again = load(parent, &IngestOptions::default());
    let a: Vec<&str> = items.iter().map(|i| i.scene.scene_id.as_str()).collect();
    let b: Vec<&str> = again.iter().map(|i| i.scene.scene_id.as_str()).collect();
    assert_eq!(a, b);
}

#[test]
fn rectangles_by_hand_from_the_raw_lines() {
    let Some(root) = samples() else { return };
    let items = load(&root, &IngestOptions::default());
    for item in items.iter().step_by(4) {
        let txt = root.join(item.scene.source_path.replace("_RGB.png", "_grasps.txt"));
        let raw = std::fs::read_to_string(&txt).unwrap();
        let lines: Vec<&str> = raw.split("\r\n").filter(|l| !l.is_empty()).collect();
        assert_eq!(lines.len(), item.grasps.len());
        for k in [0, lines.len() / 2, lines.len() - 1] {
            let v: Vec<f64> = lines[k].split(';').map(|f| f.parse().unwrap()).collect();
            let g = &item.grasps[k];
            assert_eq!(
                (g.x_px, g.y_px, g.width_px, g.jaw_px),
                (v[0], v[1], v[3], v[4]),
                "{}",
                lines[k]
            );
            let theta = wrap(-v[2] * std::f64::consts::PI / 180.0);
            assert!(
                (g.theta_rad - theta).abs() < 1e-12,
                "{} vs {theta}",
                g.theta_rad
            );
        }
    }
    // The very first line of the set, literally: 470.14815;253.89551;68.2615;25.5;25.6211.
    let g = &items[0].grasps[0];
    assert_eq!(
        (g.x_px, g.y_px, g.width_px, g.jaw_px),
        (470.14815, 253.89551, 25.5, 25.6211)
    );
    assert!((g.theta_rad - (-68.2615f64).to_radians()).abs() < 1e-12);
}

#[test]
fn depth_ranges_perfect_and_stereo() {
    let Some(root) = samples() else { return };
    let items = load(&root, &IngestOptions::default());
    let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
    for item in &items {
        let s = &item.scene;
        assert_eq!(s.depth_kind.as_deref(), Some("camera_z"));
        let d = decode_depth_m(s.depth_m.as_ref().unwrap(), 1024, 1024).unwrap();
        assert!(d.iter().all(|&v| v > 0.0), "perfect depth has no holes");
        lo = d.iter().copied().fold(lo, f32::min);
        hi = d.iter().copied().fold(hi, f32::max);
    }
    // Over the 18 views: 1.3768–1.5743 m (PROVENANCE's "e.g. 1.41–1.57 m" is one view's range;
    // the nearest object surfaces of 2206… reach 1.377 m).
    assert!((1.37..1.42).contains(&lo), "min {lo}");
    assert!((1.57..1.58).contains(&hi), "max {hi}");

    let stereo = load(
        &root,
        &IngestOptions {
            jacquard_depth: JacquardDepth::Stereo,
            ..IngestOptions::default()
        },
    );
    let (mut zeros, mut total) = (0usize, 0usize);
    for item in &stereo {
        let s = &item.scene;
        assert_eq!(s.depth_kind.as_deref(), Some("stereo"));
        let d = decode_depth_m(s.depth_m.as_ref().unwrap(), 1024, 1024).unwrap();
        assert!(d.iter().all(|&v| v >= 0.0), "the −1 holes became 0");
        zeros += d.iter().filter(|&&v| v == 0.0).count();
        total += d.len();
    }
    let share = zeros as f64 / total as f64;
    assert!(share > 0.0005 && share < 0.02, "stereo hole share {share}");
}

/// Overlay check against `_mask.png`. The rectangle centre is on the mask for 86.4 % of the
/// 2172 grasps (1876): grasps across a gap of the object (a handle, the opening of a frame)
/// have their centre in the gap, so the bar is 85 %. Stronger checks of the geometry: the
/// opening axis (centre ± width/2 along θ) crosses the mask for every grasp, and both finger
/// ends lie off the object far more often with θ as converted than with its sign flipped.
#[test]
fn grasp_centres_fall_on_the_object_mask() {
    let Some(root) = samples() else { return };
    let items = load(&root, &IngestOptions::default());
    let (mut centre_on, mut axis_crosses, mut ends_off, mut ends_off_flipped, mut total) =
        (0, 0, 0, 0, 0);
    for item in &items {
        let mask =
            image::load_from_memory(item.scene.mask.as_ref().unwrap().bytes.as_ref().unwrap())
                .unwrap()
                .into_luma8();
        let on = |x: f64, y: f64| {
            let (x, y) = (x.round(), y.round());
            (0.0..1024.0).contains(&x)
                && (0.0..1024.0).contains(&y)
                && mask.get_pixel(x as u32, y as u32).0[0] > 0
        };
        for g in &item.grasps {
            total += 1;
            if on(g.x_px, g.y_px) {
                centre_on += 1;
            }
            // Unit opening axis in (x, y-down): (cos θ, −sin θ).
            let axis = |sign: f64| (g.theta_rad.cos(), -sign * g.theta_rad.sin());
            let (ux, uy) = axis(1.0);
            if (0..=20).any(|k| {
                let t = (f64::from(k) / 20.0 - 0.5) * g.width_px;
                on(g.x_px + t * ux, g.y_px + t * uy)
            }) {
                axis_crosses += 1;
            }
            let h = g.width_px / 2.0;
            for (sign, count) in [(1.0, &mut ends_off), (-1.0, &mut ends_off_flipped)] {
                let (ux, uy) = axis(sign);
                if !on(g.x_px + h * ux, g.y_px + h * uy) && !on(g.x_px - h * ux, g.y_px - h * uy) {
                    *count += 1;
                }
            }
        }
    }
    let share = f64::from(centre_on) / f64::from(total);
    eprintln!(
        "of {total} grasps: centre on mask {centre_on} ({share:.4}), axis crosses {axis_crosses}, \
         finger ends off {ends_off} (sign flipped: {ends_off_flipped})"
    );
    assert_eq!(total, 2172);
    assert!(share >= 0.85, "only {share} of the centres are on the mask");
    assert_eq!(axis_crosses, total);
    assert!(ends_off > 3 * total / 4, "{ends_off}");
    assert!(
        ends_off > ends_off_flipped + total / 4,
        "{ends_off} vs flipped {ends_off_flipped}"
    );
}

#[test]
fn background_removal_and_colour_space() {
    let Some(root) = samples() else { return };
    let one = tempfile::tempdir().unwrap();
    // One view, copied, to keep the test fast.
    let object = "1d7830c5d0322518d95aa859a460a9ec";
    std::fs::create_dir_all(one.path().join(object)).unwrap();
    for suffix in ["RGB.png", "mask.png", "perfect_depth.tiff", "grasps.txt"] {
        let name = format!("0_{object}_{suffix}");
        std::fs::copy(
            root.join(object).join(&name),
            one.path().join(object).join(&name),
        )
        .unwrap();
    }
    let plain = load(one.path(), &IngestOptions::default());
    let removed = load(
        one.path(),
        &IngestOptions {
            background: Background::Remove,
            color_space: ColorSpace::Yuv,
            ..IngestOptions::default()
        },
    );
    let (p, r) = (&plain[0].scene, &removed[0].scene);
    assert_eq!(p.scene_id, r.scene_id);
    let mask = image::load_from_memory(p.mask.as_ref().unwrap().bytes.as_ref().unwrap())
        .unwrap()
        .into_luma8();
    let rgb = image::load_from_memory(p.rgb.bytes.as_ref().unwrap())
        .unwrap()
        .into_rgb8();
    let yuv = image::load_from_memory(r.rgb.bytes.as_ref().unwrap())
        .unwrap()
        .into_rgb8();
    let dp = decode_depth_m(p.depth_m.as_ref().unwrap(), 1024, 1024).unwrap();
    let dr = decode_depth_m(r.depth_m.as_ref().unwrap(), 1024, 1024).unwrap();
    let mut object_px = 0;
    for (i, (x, y, m)) in mask.enumerate_pixels().enumerate() {
        if m.0[0] > 0 {
            object_px += 1;
            assert_eq!(
                yuv.get_pixel(x, y).0,
                color::rgb_to_yuv(rgb.get_pixel(x, y).0)
            );
            assert_eq!(dr[i], dp[i]);
        } else {
            assert_eq!(yuv.get_pixel(x, y).0, [0, 0, 0]);
            assert_eq!(dr[i], 0.0);
        }
    }
    assert!(object_px > 1000);
    assert_eq!(plain[0].grasps, removed[0].grasps);
}

#[test]
fn chunks_arrive_in_order_and_bounded() {
    let Some(root) = samples() else { return };
    let options = IngestOptions {
        batch_size: 4,
        ..IngestOptions::default()
    };
    let mut sizes = Vec::new();
    let mut ids = Vec::new();
    let summary = ingest(Format::Jacquard, &root, &options, &mut |chunk| {
        sizes.push(chunk.len());
        ids.extend(chunk.into_iter().map(|i| i.scene.scene_id));
        Ok(())
    })
    .unwrap();
    assert_eq!(sizes, [4, 4, 4, 4, 2]);
    assert_eq!(summary.scenes, 18);
    assert_eq!(summary.grasps, 2172);
    let all = load(&root, &IngestOptions::default());
    let expected: Vec<String> = all.into_iter().map(|i| i.scene.scene_id).collect();
    assert_eq!(ids, expected);
}

#[test]
fn bench_helper_counts_views() {
    let Some(root) = samples() else { return };
    let r = grasp_ingest::bench_jacquard(&root, 1).unwrap();
    assert_eq!(r.views, 18);
    assert!(r.seconds > 0.0 && r.views_per_s() > 0.0);
    eprintln!(
        "bench_jacquard: {} views in {:.2} s = {:.1} views/s",
        r.views,
        r.seconds,
        r.views_per_s()
    );
}

#[test]
fn corrupt_view_is_skipped_with_its_file() {
    let Some(root) = samples() else { return };
    let dir = tempfile::tempdir().unwrap();
    let object = "1d7830c5d0322518d95aa859a460a9ec";
    std::fs::create_dir_all(dir.path().join(object)).unwrap();
    for i in 0..3 {
        for suffix in ["RGB.png", "mask.png", "perfect_depth.tiff", "grasps.txt"] {
            let name = format!("{i}_{object}_{suffix}");
            std::fs::copy(
                root.join(object).join(&name),
                dir.path().join(object).join(&name),
            )
            .unwrap();
        }
    }
    // View 1: truncated depth tiff; view 2: a malformed grasp line at line 3.
    let tiff = dir
        .path()
        .join(object)
        .join(format!("1_{object}_perfect_depth.tiff"));
    let bytes = std::fs::read(&tiff).unwrap();
    std::fs::write(&tiff, &bytes[..bytes.len() / 3]).unwrap();
    let txt = dir
        .path()
        .join(object)
        .join(format!("2_{object}_grasps.txt"));
    let text = std::fs::read_to_string(&txt).unwrap();
    let mut lines: Vec<&str> = text.split("\r\n").collect();
    lines[2] = "1;2;3;4";
    std::fs::write(&txt, lines.join("\r\n")).unwrap();

    let (items, summary) =
        ingest_all(Format::Jacquard, dir.path(), &IngestOptions::default()).unwrap();
    assert_eq!(items.len(), 1);
    assert_eq!(
        summary.skipped_items.len(),
        2,
        "{:?}",
        summary.skipped_items
    );
    let s = &summary.skipped_items;
    assert!(
        s[0].reason
            .contains("1_1d7830c5d0322518d95aa859a460a9ec_perfect_depth.tiff"),
        "{}",
        s[0].reason
    );
    assert_eq!(s[1].line, Some(3));
    assert!(
        s[1].reason
            .contains("2_1d7830c5d0322518d95aa859a460a9ec_grasps.txt"),
        "{}",
        s[1].reason
    );
    assert!(s[1].reason.contains("line 3"), "{}", s[1].reason);
}
