//! Synthetic grasp scenes for tests, demos and benchmarks: one bar of random colour, size,
//! place and orientation on a noisy background, with depth and mask, and three successful
//! grasps across the bar (centre and ±half a jaw along it) plus one failed grasp along it.

use std::f64::consts::FRAC_PI_2;

use grasp_geom::wrap_half_pi;
use grasp_schema::{GraspRecord, Image, SceneRecord};
use image::{GrayImage, Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::SceneItem;

/// `n` scenes of `size × size` pixels, deterministic in `seed`.
pub fn bar_scenes(n: usize, size: u32, seed: u64) -> Vec<SceneItem> {
    (0..n).map(|i| bar_scene(size, seed, i as u64)).collect()
}

/// Scene `index` of [`bar_scenes`].
pub fn bar_scene(size: u32, seed: u64, index: u64) -> SceneItem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index);
    let s = f64::from(size);
    let cx = rng.random_range(0.3..0.7) * s;
    let cy = rng.random_range(0.3..0.7) * s;
    let len = rng.random_range(0.35..0.6) * s;
    let thick = rng.random_range(0.1..0.16) * s;
    let phi = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
    let colour = [
        rng.random_range(120..=255u8),
        rng.random_range(60..=255u8),
        rng.random_range(0..=200u8),
    ];
    let (sin, cos) = phi.sin_cos();
    // Bar axis in (x, y-down): (cos φ, −sin φ); across it: (sin φ, cos φ).
    let mut rgb = RgbImage::new(size, size);
    let mut mask = GrayImage::new(size, size);
    let mut depth = vec![0f32; (size * size) as usize];
    for y in 0..size {
        for x in 0..size {
            let (dx, dy) = (f64::from(x) - cx, f64::from(y) - cy);
            let u = dx * cos - dy * sin;
            let v = dx * sin + dy * cos;
            let inside = u.abs() <= len / 2.0 && v.abs() <= thick / 2.0;
            let noise: u8 = rng.random_range(0..24);
            let px = if inside {
                Rgb(colour)
            } else {
                Rgb([30 + noise, 30 + noise, 40 + noise])
            };
            rgb.put_pixel(x, y, px);
            mask.put_pixel(x, y, image::Luma([if inside { 255 } else { 0 }]));
            depth[(y * size + x) as usize] = if inside { 0.95 } else { 1.0 };
        }
    }
    let id = grasp_schema::content_id(&[
        b"grasp-train-synth",
        &seed.to_le_bytes(),
        &index.to_le_bytes(),
    ]);
    let theta = wrap_half_pi(phi + FRAC_PI_2);
    let jaw = 0.25 * len;
    let mut grasps = Vec::new();
    for (k, off) in [0.0, -0.5 * jaw, 0.5 * jaw].into_iter().enumerate() {
        grasps.push(grasp(
            &id,
            k as u32,
            cx + off * cos,
            cy - off * sin,
            1.6 * thick,
            jaw,
            theta,
            true,
        ));
    }
    // A failed grasp along the bar (the jaws would close on its ends).
    grasps.push(grasp(&id, 3, cx, cy, 1.2 * len, thick, phi, false));
    let scene = SceneRecord {
        scene_id: id.clone(),
        source: "synthetic".into(),
        object_id: format!("bar-{index}"),
        width_px: size,
        height_px: size,
        rgb: Image::png(grasp_augment::encode_png_rgb(&rgb), None),
        mask: Some(Image::png(grasp_augment::encode_png_gray(&mask), None)),
        depth_m: Some(grasp_schema::encode_depth_m(&depth)),
        depth_kind: Some("camera_z".into()),
        fx: None,
        fy: None,
        cx: None,
        cy: None,
        world_from_camera: None,
        source_path: "grasp-train synth".into(),
        sim: None,
        augment_of: None,
        augment_params: None,
    };
    SceneItem { scene, grasps }
}

fn grasp(
    id: &str,
    k: u32,
    x: f64,
    y: f64,
    w: f64,
    jaw: f64,
    theta: f64,
    success: bool,
) -> GraspRecord {
    GraspRecord {
        scene_id: id.to_owned(),
        grasp_index: k,
        x_px: x,
        y_px: y,
        width_px: w,
        jaw_px: jaw,
        theta_rad: wrap_half_pi(theta),
        success,
        label_source: "synthetic".into(),
        score: None,
        trial: None,
    }
}
