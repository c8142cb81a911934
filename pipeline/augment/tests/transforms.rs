//! Geometry and pixel tests of the transforms: labels and pixels stay in correspondence.

use std::f64::consts::{FRAC_PI_2, PI};

use grasp_augment::{
    Affine2, DepthNoise, DropRule, Photometric, Sample, SampleGrasp, TransformParams, apply,
    image_centre,
};
use grasp_geom::{GraspRect, angle_diff_rad};
use image::{GrayImage, Luma, Rgb, RgbImage};
use proptest::prelude::*;

/// Geometric-only params (no photometric change, no depth noise).
fn geo(
    out: [u32; 2],
    centre: [f64; 2],
    crop: f64,
    zoom: f64,
    rot: f64,
    flip_h: bool,
    flip_v: bool,
) -> TransformParams {
    TransformParams {
        output_size: out,
        centre_px: centre,
        crop_px: crop,
        zoom,
        rotation_rad: rot,
        flip_h,
        flip_v,
        antialias: true,
        drop_rule: DropRule::Centre,
        photometric: Photometric::IDENTITY,
        depth: DepthNoise {
            sigma_m: 0.0,
            seed: 0,
            holes: Vec::new(),
        },
    }
}

fn grasp(rect: GraspRect, index: u32) -> SampleGrasp {
    SampleGrasp {
        rect,
        success: !index.is_multiple_of(3),
        index,
    }
}

/// 256×256, R = x, G = y: the colour says where a pixel came from.
fn gradient_sample(grasps: Vec<SampleGrasp>) -> Sample {
    let rgb = RgbImage::from_fn(256, 256, |x, y| Rgb([x as u8, y as u8, 128]));
    Sample {
        rgb,
        depth_m: None,
        mask: None,
        grasps,
    }
}

/// 256×256 in 32×32 blocks, each with its own colour, mask value and depth.
fn block_sample(grasps: Vec<SampleGrasp>) -> Sample {
    let id = |x: u32, y: u32| (y / 32) * 8 + x / 32;
    let rgb = RgbImage::from_fn(256, 256, |x, y| {
        let (bx, by) = ((x / 32) as u8, (y / 32) as u8);
        Rgb([
            bx * 32 + 16,
            by * 32 + 16,
            bx.wrapping_mul(37) ^ by.wrapping_mul(101),
        ])
    });
    let mask = GrayImage::from_fn(256, 256, |x, y| Luma([id(x, y) as u8]));
    let depth = (0..256 * 256)
        .map(|i| 0.5 + id(i % 256, i / 256) as f32 * 0.01)
        .collect();
    Sample {
        rgb,
        depth_m: Some(depth),
        mask: Some(mask),
        grasps,
    }
}

/// Bilinear sample of an RGB image at a sub-pixel point.
fn sample_at(img: &RgbImage, p: [f64; 2]) -> [f64; 3] {
    let (x0, y0) = (p[0].floor(), p[1].floor());
    let (fx, fy) = (p[0] - x0, p[1] - y0);
    let px = |x: f64, y: f64| {
        let c = img.get_pixel(x as u32, y as u32).0;
        [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])]
    };
    let (a, b, c, d) = (
        px(x0, y0),
        px(x0 + 1.0, y0),
        px(x0, y0 + 1.0),
        px(x0 + 1.0, y0 + 1.0),
    );
    [0, 1, 2].map(|k| {
        (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy
    })
}

fn within(p: [f64; 2], size: [u32; 2], margin: f64) -> bool {
    p[0] >= margin
        && p[1] >= margin
        && p[0] <= f64::from(size[0]) - 1.0 - margin
        && p[1] <= f64::from(size[1]) - 1.0 - margin
}

fn rect_strategy() -> impl Strategy<Value = GraspRect> {
    (
        20.0..236.0f64,
        20.0..236.0f64,
        4.0..60.0f64,
        2.0..30.0f64,
        -PI..PI,
    )
        .prop_map(|(x, y, w, j, t)| GraspRect::new(x, y, w, j, t))
}

/// A random similarity: rotation about a point, uniform scale, optional mirrors, translation.
fn similarity_strategy() -> impl Strategy<Value = Affine2> {
    (
        -2.0 * PI..2.0 * PI,
        (0.0..256.0f64, 0.0..256.0f64),
        0.2..4.0f64,
        any::<bool>(),
        any::<bool>(),
        (-300.0..300.0f64, -300.0..300.0f64),
    )
        .prop_map(|(a, p, s, fh, fv, t)| {
            let mut m = Affine2::rotate_about(a, [p.0, p.1]).then(&Affine2::scale(s));
            if fh {
                m = m.then(&Affine2::flip_h(224));
            }
            if fv {
                m = m.then(&Affine2::flip_v(97));
            }
            m.then(&Affine2::translate(t.0, t.1))
        })
}

proptest! {
    /// Corners of the mapped rectangle = mapped corners, precisely: for a similarity `A`,
    /// `A(r.corners()[k]) == A.map_rect(r).corners()[perm[k]]` (to 1e-9 relative), where
    /// `perm` is `[0,1,2,3]` or `[2,3,0,1]` without a mirror (the latter when wrapping θ
    /// reversed the opening axis) and `[3,2,1,0]` or `[1,0,3,2]` with a mirror (orientation
    /// reversed). In all four, opening edges map onto opening edges.
    #[test]
    fn mapped_corners_are_the_corners_of_the_mapped_rectangle(r in rect_strategy(), m in similarity_strategy()) {
        let mapped = m.map_rect(&r);
        let perm = m.corner_permutation(&r);
        if m.det() > 0.0 {
            prop_assert!(perm == [0, 1, 2, 3] || perm == [2, 3, 0, 1], "{perm:?}");
        } else {
            prop_assert!(perm == [3, 2, 1, 0] || perm == [1, 0, 3, 2], "{perm:?}");
        }
        let (orig, new) = (r.corners(), mapped.corners());
        let tol = 1e-9 * (1.0 + m.scale_factor() * 300.0 + m.tx.abs() + m.ty.abs());
        for k in 0..4 {
            let q = m.apply(orig[k]);
            let p = new[perm[k]];
            prop_assert!((q[0] - p[0]).abs() < tol && (q[1] - p[1]).abs() < tol, "corner {k}: {q:?} vs {p:?}");
        }
        prop_assert!((-FRAC_PI_2..FRAC_PI_2).contains(&mapped.theta_rad));
        let s = m.scale_factor();
        prop_assert!((mapped.width_px - r.width_px * s).abs() < 1e-9 * mapped.width_px.max(1.0));
        prop_assert!((mapped.jaw_px - r.jaw_px * s).abs() < 1e-9 * mapped.jaw_px.max(1.0));
    }

    /// Rotating by α and then by −α (two augmentations) gives back the labels (to 1e-9) and,
    /// inside the disc that stayed in view, the image up to two bilinear resamplings.
    #[test]
    fn rotate_then_unrotate_is_identity(alpha in -PI..PI, rects in prop::collection::vec((-35.0..35.0f64, -35.0..35.0f64, 4.0..40.0f64, 2.0..20.0f64, -PI..PI), 1..8)) {
        let n = 129u32;
        let c = image_centre([n, n]);
        let rgb = RgbImage::from_fn(n, n, |x, y| {
            let (xf, yf) = (f64::from(x), f64::from(y));
            Rgb([
                (128.0 + 90.0 * (xf / 13.0).sin()) as u8,
                (128.0 + 90.0 * (yf / 17.0).cos()) as u8,
                (128.0 + 60.0 * ((xf + yf) / 23.0).sin()) as u8,
            ])
        });
        let grasps = rects.iter().enumerate().map(|(i, &(dx, dy, w, j, t))| grasp(GraspRect::new(c[0] + dx, c[1] + dy, w, j, t), i as u32)).collect();
        let sample = Sample { rgb, depth_m: None, mask: None, grasps };
        let there = geo([n, n], c, f64::from(n), 1.0, alpha, false, false);
        let back = geo([n, n], c, f64::from(n), 1.0, -alpha, false, false);
        let (mid, d1) = apply(&sample, &there);
        let (out, d2) = apply(&mid, &back);
        prop_assert_eq!((d1, d2), (0, 0));
        for (a, b) in sample.grasps.iter().zip(&out.grasps) {
            prop_assert_eq!(a.index, b.index);
            prop_assert!((a.rect.x_px - b.rect.x_px).abs() < 1e-9 && (a.rect.y_px - b.rect.y_px).abs() < 1e-9);
            prop_assert!((a.rect.width_px - b.rect.width_px).abs() < 1e-9 && (a.rect.jaw_px - b.rect.jaw_px).abs() < 1e-9);
            prop_assert!(angle_diff_rad(a.rect.theta_rad, b.rect.theta_rad) < 1e-9);
        }
        let (mut sum, mut count, mut worst) = (0.0, 0.0, 0.0f64);
        for y in 0..n {
            for x in 0..n {
                let r = (f64::from(x) - c[0]).hypot(f64::from(y) - c[1]);
                if r < c[0] - 3.0 {
                    for k in 0..3 {
                        let d = (f64::from(sample.rgb.get_pixel(x, y)[k]) - f64::from(out.rgb.get_pixel(x, y)[k])).abs();
                        sum += d;
                        count += 1.0;
                        worst = worst.max(d);
                    }
                }
            }
        }
        prop_assert!(sum / count < 2.5, "mean abs difference {}", sum / count);
        prop_assert!(worst <= 24.0, "worst difference {worst}");
    }

    /// Mirroring twice is exactly the identity on pixels (rgb, depth, mask: bit-identical)
    /// and, to f64 rounding of `(W − 1) − x`, on labels; the composed affine is exactly
    /// the identity.
    #[test]
    fn flip_twice_is_identity(w in 2u32..70, h in 2u32..70, fh in any::<bool>(), fv in any::<bool>(), seed in any::<u64>(), rects in prop::collection::vec(rect_strategy(), 0..6)) {
        let mut state = seed | 1;
        let mut next = move || { state ^= state << 13; state ^= state >> 7; state ^= state << 17; state };
        let rgb = RgbImage::from_fn(w, h, |_, _| { let v = next(); Rgb([v as u8, (v >> 8) as u8, (v >> 16) as u8]) });
        let mask = GrayImage::from_fn(w, h, |x, y| Luma([((x * 31 + y * 7) % 256) as u8]));
        let depth = (0..w * h).map(|i| if i % 5 == 0 { 0.0 } else { 0.3 + i as f32 * 1e-3 }).collect();
        // Centres spread over the image (inside it, so none is dropped).
        let (sx, sy) = (f64::from(w - 1) / 256.0, f64::from(h - 1) / 256.0);
        let grasps = rects.iter().enumerate().map(|(i, r)| grasp(GraspRect::new(r.x_px * sx, r.y_px * sy, r.width_px, r.jaw_px, r.theta_rad), i as u32)).collect();
        let sample = Sample { rgb, depth_m: Some(depth), mask: Some(mask), grasps };
        let p = geo([w, h], image_centre([w, h]), f64::from(w.min(h)), 1.0, 0.0, fh, fv);
        prop_assert_eq!(p.affine().then(&p.affine()), Affine2::IDENTITY);
        let (once, _) = apply(&sample, &p);
        let (twice, _) = apply(&once, &p);
        prop_assert!(twice.rgb == sample.rgb);
        prop_assert!(twice.depth_m == sample.depth_m);
        prop_assert!(twice.mask == sample.mask);
        prop_assert_eq!(twice.grasps.len(), sample.grasps.len());
        for (a, b) in sample.grasps.iter().zip(&twice.grasps) {
            prop_assert!((a.rect.x_px - b.rect.x_px).abs() < 1e-12 && (a.rect.y_px - b.rect.y_px).abs() < 1e-12);
            prop_assert_eq!((a.rect.width_px, a.rect.jaw_px), (b.rect.width_px, b.rect.jaw_px));
            prop_assert!(angle_diff_rad(a.rect.theta_rad, b.rect.theta_rad) < 1e-12);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The input pixel under a grasp centre is the output pixel under the transformed centre:
    /// blocks of unique colour / mask value / depth, grasp centres near block centres, any
    /// rotation, mirror, zoom, crop and shift; rgb, mask and depth compared exactly.
    #[test]
    fn pixel_under_the_centre_is_kept(
        rot in -PI..PI, zoom in 0.7..1.6f64, crop in 160.0..256.0f64,
        centre in (60.0..196.0f64, 60.0..196.0f64), fh in any::<bool>(), fv in any::<bool>(),
        picks in prop::collection::vec((0u32..8, 0u32..8, -1.5..1.5f64, -1.5..1.5f64, -PI..PI), 1..20),
    ) {
        let grasps = picks.iter().enumerate().map(|(i, &(bx, by, jx, jy, t))| {
            grasp(GraspRect::new(f64::from(bx * 32) + 15.5 + jx, f64::from(by * 32) + 15.5 + jy, 20.0, 8.0, t), i as u32)
        }).collect();
        let sample = block_sample(grasps);
        let p = geo([96, 96], [centre.0, centre.1], crop, zoom, rot, fh, fv);
        let (out, dropped) = apply(&sample, &p);
        prop_assert_eq!(out.grasps.len() + dropped, sample.grasps.len());
        let depth_in = sample.depth_m.as_ref().unwrap();
        let depth_out = out.depth_m.as_ref().unwrap();
        for g in &out.grasps {
            let o = sample.grasps[g.index as usize].rect;
            let (ix, iy) = (o.x_px.round() as u32, o.y_px.round() as u32);
            let (ox, oy) = (g.rect.x_px.round() as u32, g.rect.y_px.round() as u32);
            prop_assert_eq!(out.rgb.get_pixel(ox, oy), sample.rgb.get_pixel(ix, iy));
            prop_assert_eq!(out.mask.as_ref().unwrap().get_pixel(ox, oy), sample.mask.as_ref().unwrap().get_pixel(ix, iy));
            prop_assert_eq!(depth_out[(oy * 96 + ox) as usize], depth_in[(iy * 256 + ix) as usize]);
        }
    }

    /// Each transformed rectangle sits on the same image content as the original: on an
    /// image whose colour is its own coordinates (R = x, G = y), the output colour at every
    /// corner of the new rectangle is the position of an original corner, and the colours at
    /// the midpoints of the new opening edges are the positions of the original opening
    /// edges' midpoints (so θ, mirrored or not, points the right way).
    #[test]
    fn rectangles_sit_on_the_same_content(
        rot in -PI..PI, zoom in 0.6..1.6f64, crop in 128.0..256.0f64,
        centre in (64.0..192.0f64, 64.0..192.0f64), fh in any::<bool>(), fv in any::<bool>(),
        rects in prop::collection::vec(rect_strategy(), 1..10),
    ) {
        let sample = gradient_sample(rects.iter().enumerate().map(|(i, r)| grasp(*r, i as u32)).collect());
        let p = geo([128, 128], [centre.0, centre.1], crop, zoom, rot, fh, fv);
        let (out, _) = apply(&sample, &p);
        // Output pixels next to q read the input up to ~1.5/scale px away: keep clear of edges.
        let margin_in = 3.0 + 2.0 / p.scale();
        let mid = |a: [f64; 2], b: [f64; 2]| [f64::midpoint(a[0], b[0]), f64::midpoint(a[1], b[1])];
        for g in &out.grasps {
            let o = sample.grasps[g.index as usize].rect.corners();
            let n = g.rect.corners();
            let check = |q: [f64; 2], candidates: &[[f64; 2]]| -> Result<(), TestCaseError> {
                if !within(q, [128, 128], 1.0) || candidates.iter().any(|c| !within(*c, [256, 256], margin_in)) {
                    return Ok(());
                }
                let col = sample_at(&out.rgb, q);
                let hit = candidates.iter().any(|c| (col[0] - c[0]).abs() < 1.2 && (col[1] - c[1]).abs() < 1.2);
                prop_assert!(hit, "colour {col:?} at {q:?}, expected one of {candidates:?}");
                Ok(())
            };
            for q in n {
                check(q, &o)?;
            }
            let opening = [mid(o[0], o[1]), mid(o[2], o[3])];
            check(mid(n[0], n[1]), &opening)?;
            check(mid(n[2], n[3]), &opening)?;
        }
    }
}

#[test]
fn theta_follows_the_image_under_each_flip_and_a_quarter_turn() {
    // One rectangle at 30° on a 101×101 image; the expected new θ per transform, by hand.
    let r = GraspRect::new(60.0, 40.0, 20.0, 6.0, 30f64.to_radians());
    let sample = gradient_sample(vec![grasp(r, 0)]);
    let c = image_centre([256, 256]);
    let cases = [
        (false, false, 0.0, 30.0),
        (true, false, 0.0, -30.0),
        (false, true, 0.0, -30.0),
        (true, true, 0.0, 30.0),
        (false, false, 90.0, -60.0), // 30 + 90 = 120 ≡ −60
        (true, false, 90.0, 60.0),   // mirrored first: −30 + 90
    ];
    for (fh, fv, rot, want) in cases {
        let p = geo([256, 256], c, 256.0, 1.0, f64::to_radians(rot), fh, fv);
        let (out, _) = apply(&sample, &p);
        let t = out.grasps[0].rect.theta_rad.to_degrees();
        assert!(
            (t - want).abs() < 1e-9,
            "flip_h={fh} flip_v={fv} rot={rot}: θ = {t}, want {want}"
        );
    }
    // Horizontal flip moves x to 255 − x.
    let p = geo([256, 256], c, 256.0, 1.0, 0.0, true, false);
    let (out, _) = apply(&sample, &p);
    assert!((out.grasps[0].rect.x_px - 195.0).abs() < 1e-12);
    assert!((out.grasps[0].rect.y_px - 40.0).abs() < 1e-12);
}

#[test]
fn drop_rules_count_what_leaves_the_image() {
    let rects = vec![
        grasp(GraspRect::new(128.0, 128.0, 20.0, 8.0, 0.0), 0), // stays well inside
        grasp(GraspRect::new(40.0, 128.0, 40.0, 8.0, 0.0), 1),  // centre inside, a corner out
        grasp(GraspRect::new(10.0, 128.0, 20.0, 8.0, 0.0), 2),  // centre out
    ];
    let sample = gradient_sample(rects);
    // Crop 192 px around the centre onto 192 px: x ∈ [32, 224) stays.
    let mut p = geo(
        [192, 192],
        image_centre([256, 256]),
        192.0,
        1.0,
        0.0,
        false,
        false,
    );
    let (out, dropped) = apply(&sample, &p);
    assert_eq!(
        (
            out.grasps.iter().map(|g| g.index).collect::<Vec<_>>(),
            dropped
        ),
        (vec![0, 1], 1)
    );
    p.drop_rule = DropRule::AnyCorner;
    let (out, dropped) = apply(&sample, &p);
    assert_eq!(
        (
            out.grasps.iter().map(|g| g.index).collect::<Vec<_>>(),
            dropped
        ),
        (vec![0], 2)
    );
}

#[test]
fn invalid_depth_stays_invalid_and_valid_stays_valid_outside_holes() {
    let (w, h) = (80u32, 60u32);
    let depth: Vec<f32> = (0..w * h)
        .map(|i| {
            if (i * 7919) % 11 < 3 {
                0.0
            } else {
                0.2 + (i % 97) as f32 * 0.01
            }
        })
        .collect();
    let sample = Sample {
        rgb: RgbImage::new(w, h),
        depth_m: Some(depth.clone()),
        mask: None,
        grasps: Vec::new(),
    };
    let mut p = geo([50, 50], [41.0, 28.5], 55.0, 1.3, 0.7, true, false);
    // Noise far larger than the depth itself: still no valid pixel turns invalid.
    p.depth = DepthNoise {
        sigma_m: 0.5,
        seed: 99,
        holes: vec![grasp_augment::Hole {
            x_px: 20.0,
            y_px: 25.0,
            radius_px: 6.0,
        }],
    };
    let (out, _) = apply(&sample, &p);
    let inv = p.affine().inverse().unwrap();
    let d = out.depth_m.unwrap();
    let (mut changed, mut valid) = (0, 0);
    for v in 0..50u32 {
        for u in 0..50u32 {
            let [x, y] = inv.apply([f64::from(u), f64::from(v)]);
            let (xi, yi) = ((x + 0.5).floor(), (y + 0.5).floor());
            let src = (xi >= 0.0 && yi >= 0.0 && xi < f64::from(w) && yi < f64::from(h))
                .then(|| depth[(yi as u32 * w + xi as u32) as usize]);
            let in_hole = (f64::from(u) - 20.0).hypot(f64::from(v) - 25.0) <= 6.0;
            let got = d[(v * 50 + u) as usize];
            match src {
                Some(s) if s > 0.0 && !in_hole => {
                    assert!(got > 0.0, "valid depth became invalid at ({u}, {v})");
                    valid += 1;
                    if got != s {
                        changed += 1;
                    }
                }
                _ => assert_eq!(got, 0.0, "invalid depth became valid at ({u}, {v})"),
            }
        }
    }
    assert!(
        valid > 500 && changed > valid / 2,
        "{valid} valid, {changed} changed"
    );
}

#[test]
fn photometric_changes_only_rgb_and_only_pixels_from_the_image() {
    let sample = block_sample(vec![grasp(GraspRect::new(100.0, 100.0, 20.0, 8.0, 0.2), 0)]);
    let mut p = geo([64, 64], [20.0, 20.0], 128.0, 1.0, 0.3, false, false);
    let (plain, _) = apply(&sample, &p);
    p.photometric = Photometric {
        brightness: 1.2,
        contrast: 0.8,
        saturation: 1.3,
        hue_rad: 0.4,
    };
    let (jit, _) = apply(&sample, &p);
    assert_eq!(plain.depth_m, jit.depth_m);
    assert_eq!(plain.mask, jit.mask);
    assert_eq!(plain.grasps, jit.grasps);
    assert_ne!(plain.rgb, jit.rgb);
    // The crop reaches past the top-left corner: those pixels stay black.
    assert_eq!(jit.rgb.get_pixel(0, 0), &Rgb([0, 0, 0]));
}
