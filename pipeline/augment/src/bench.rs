//! Throughput measurement on a synthetic Jacquard-like view.

use std::time::Instant;

use grasp_schema::{GraspRecord, Image, SceneRecord};
use image::{GrayImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{
    AugmentConfig, augment_decoded, augment_for_training, decode_scene, encode_png_gray,
    encode_png_rgb, encode_scene,
};

/// A synthetic view shaped like a Jacquard one: `size × size` RGB (a shaded table with fine
/// noise and a coloured elliptical object), `camera_z` depth (a plane near 1 m, the object
/// raised, a few invalid pixels), an object mask, and `n_grasps` rectangles on the object.
pub fn jacquard_like_scene(
    size: u32,
    n_grasps: usize,
    seed: u64,
) -> (SceneRecord, Vec<GraspRecord>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = f64::from(size);
    let (cx, cy, ra, rb) = (0.5 * s, 0.52 * s, 0.22 * s, 0.12 * s);
    let tilt: f64 = 0.4;
    let inside = |x: f64, y: f64| {
        let (dx, dy) = (x - cx, y - cy);
        let (u, v) = (
            dx * tilt.cos() - dy * tilt.sin(),
            dx * tilt.sin() + dy * tilt.cos(),
        );
        (u / ra).powi(2) + (v / rb).powi(2)
    };
    let mut rgb = RgbImage::new(size, size);
    let mut mask = GrayImage::new(size, size);
    let mut depth = vec![0.0f32; (size * size) as usize];
    for y in 0..size {
        for x in 0..size {
            let (xf, yf) = (f64::from(x), f64::from(y));
            let e = inside(xf, yf);
            let noise: i32 = rng.random_range(-6..=6);
            let i = (y * size + x) as usize;
            let (px, d) = if e <= 1.0 {
                mask.put_pixel(x, y, image::Luma([255]));
                let shade = 1.0 - 0.3 * e;
                (
                    [200.0 * shade, 60.0 * shade, 40.0 + 80.0 * shade],
                    0.95 - 0.05 * (1.0 - e),
                )
            } else {
                let g = 150.0 + 60.0 * (xf / s) - 30.0 * (yf / s);
                ([g, g * 0.95, g * 0.9], 1.0 + 0.05 * (yf / s))
            };
            let c = px.map(|v| (v + f64::from(noise)).clamp(0.0, 255.0) as u8);
            rgb.put_pixel(x, y, image::Rgb(c));
            depth[i] = if rng.random::<f64>() < 0.002 {
                0.0
            } else {
                d as f32
            };
        }
    }
    let scene_id = grasp_schema::content_id(&[b"bench", &seed.to_le_bytes()]);
    let scene = SceneRecord {
        scene_id: scene_id.clone(),
        source: "bench".into(),
        object_id: "ellipse".into(),
        width_px: size,
        height_px: size,
        rgb: Image::png(encode_png_rgb(&rgb), None),
        mask: Some(Image::png(encode_png_gray(&mask), None)),
        depth_m: Some(grasp_schema::encode_depth_m(&depth)),
        depth_kind: Some("camera_z".into()),
        fx: None,
        fy: None,
        cx: None,
        cy: None,
        world_from_camera: None,
        source_path: "synthetic".into(),
        sim: None,
        augment_of: None,
        augment_params: None,
    };
    let grasps = (0..n_grasps)
        .map(|i| {
            let t: f64 = rng.random_range(-1.0..1.0);
            GraspRecord {
                scene_id: scene_id.clone(),
                grasp_index: i as u32,
                x_px: cx + t * ra * tilt.cos(),
                y_px: cy - t * ra * tilt.sin(),
                width_px: rng.random_range(0.8..1.2) * 2.0 * rb,
                jaw_px: rng.random_range(0.05..0.15) * s,
                theta_rad: grasp_geom::wrap_half_pi(tilt + std::f64::consts::FRAC_PI_2),
                success: true,
                label_source: "dataset".into(),
                score: None,
                trial: None,
            }
        })
        .collect();
    (scene, grasps)
}

/// Single-thread throughput of [`bench_augment`], samples per second: of wall time, and of
/// the timing thread's own CPU time (`*_cpu`; read from Linux `/proc/thread-self/stat` at
/// 10 ms resolution, `None` elsewhere), which is what one uncontended core would give when the
/// machine is busy with other work.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchReport {
    /// Samples timed per path.
    pub samples: usize,
    /// [`augment_decoded`]: a decoded view → augmented sample (params + warp + photometric +
    /// depth noise). The loader's cost when it keeps decoded views.
    pub decoded_per_s: f64,
    pub decoded_per_cpu_s: Option<f64>,
    /// [`augment_for_training`]: scene rows → decoded (PNG and depth) → augmented sample.
    pub from_records_per_s: f64,
    pub from_records_per_cpu_s: Option<f64>,
    /// The stage's cost per copy: [`augment_decoded`] + [`encode_scene`] (PNG encoding),
    /// decoding amortised away.
    pub stage_copy_per_s: f64,
    pub stage_copy_per_cpu_s: Option<f64>,
}

/// CPU time (user + system) of the calling thread, seconds, where Linux tells it.
fn thread_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, s): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((u + s) / 100.0)
}

/// Times `n` augmentations (at least 1) of a 1024×1024 [`jacquard_like_scene`] with 100
/// grasps into `cfg.output_size` RGB-D samples with labels, on the calling thread (nothing
/// here uses rayon), for the three paths of [`BenchReport`].
pub fn bench_augment(n: usize, cfg: &AugmentConfig) -> BenchReport {
    let n = n.max(1);
    let (scene, grasps) = jacquard_like_scene(1024, 100, 1);
    let sample = decode_scene(&scene, &grasps).expect("synthetic scene decodes");
    let mut sink = 0usize;
    let time = |f: &mut dyn FnMut(usize)| {
        let (t, c) = (Instant::now(), thread_cpu_s());
        for i in 0..n {
            f(i);
        }
        let wall = t.elapsed().as_secs_f64();
        let cpu = c.zip(thread_cpu_s()).map(|(a, b)| b - a);
        let rate = |secs: f64| if secs > 0.0 { n as f64 / secs } else { 0.0 };
        (rate(wall), cpu.filter(|c| *c > 0.0).map(rate))
    };
    let decoded = time(&mut |i| {
        let a = augment_decoded(&sample, &scene.scene_id, cfg, 0, i as u64);
        sink += a.sample.grasps.len();
    });
    let records = time(&mut |i| {
        let s = augment_for_training(&scene, &grasps, cfg, 0, i as u64).expect("augments");
        sink += s.grasps.len();
    });
    let stage = time(&mut |i| {
        let a = augment_decoded(&sample, &scene.scene_id, cfg, 0, i as u64);
        let (s, _) =
            encode_scene(&scene, &grasps, &a.sample, &a.params, i as u32).expect("encodes");
        sink += s.rgb.bytes.map_or(0, |b| b.len());
    });
    std::hint::black_box(sink);
    BenchReport {
        samples: n,
        decoded_per_s: decoded.0,
        decoded_per_cpu_s: decoded.1,
        from_records_per_s: records.0,
        from_records_per_cpu_s: records.1,
        stage_copy_per_s: stage.0,
        stage_copy_per_cpu_s: stage.1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_runs_and_the_scene_is_jacquard_like() {
        let (scene, grasps) = jacquard_like_scene(64, 10, 3);
        let s = decode_scene(&scene, &grasps).unwrap();
        assert_eq!(s.size(), [64, 64]);
        assert!(s.depth_m.as_ref().unwrap().contains(&0.0));
        assert_eq!(s.grasps.len(), 10);
        let r = bench_augment(1, &AugmentConfig::default());
        assert_eq!(r.samples, 1);
        assert!(r.decoded_per_s > 0.0 && r.from_records_per_s > 0.0 && r.stage_copy_per_s > 0.0);
    }
}
