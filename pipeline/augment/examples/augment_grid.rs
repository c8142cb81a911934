//! Visual check of augmentation on the real Jacquard sample: each row is one view (one per
//! object), its original and four augmented copies with a subset of the grasp rectangles
//! (the same labels, by index, in every cell of a row), plus a row of depth for the first view.
//!
//! ```text
//! cargo run -p grasp-augment --example augment_grid [JACQUARD_SAMPLES_DIR] [OUT.png]
//! ```
//! Defaults: `/work/shared/data/jacquard/Jacquard_Samples/Samples/` and `/tmp/augment_grid.png`.

use std::collections::BTreeSet;
use std::path::PathBuf;

use grasp_augment::{AugmentConfig, Sample, augment_decoded, contact_sheet, decode_scene};
use grasp_ingest::{Format, IngestOptions, ingest_all};
use image::{Rgb, RgbImage};

const COPIES: u64 = 4;
const SEED: u64 = 7;
const LABELS_PER_VIEW: usize = 6;
const CELL_PX: u32 = 320;

/// Depth as grey (near = bright) over the valid range; invalid (0) in magenta.
fn depth_image(s: &Sample) -> RgbImage {
    let [w, h] = s.size();
    let d = s.depth_m.as_ref().expect("depth");
    let valid = d.iter().copied().filter(|v| *v > 0.0);
    let (lo, hi) = valid.fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(v), b.max(v)));
    RgbImage::from_fn(w, h, |x, y| {
        let v = d[(y * w + x) as usize];
        if v > 0.0 {
            let g = (255.0 * (hi - v) / (hi - lo).max(1e-6)) as u8;
            Rgb([g, g, g])
        } else {
            Rgb([255, 0, 255])
        }
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let root = PathBuf::from(
        args.next()
            .unwrap_or_else(|| "/work/shared/data/jacquard/Jacquard_Samples/Samples/".into()),
    );
    let out = PathBuf::from(
        args.next()
            .unwrap_or_else(|| "/tmp/augment_grid.png".into()),
    );
    let (items, summary) = ingest_all(Format::Jacquard, &root, &IngestOptions::default())?;
    println!(
        "{}: {} views, {} grasps",
        root.display(),
        summary.scenes,
        summary.grasps
    );

    let cfg = AugmentConfig::default();
    let mut seen = BTreeSet::new();
    let mut cells: Vec<(Sample, String)> = Vec::new();
    let mut depth_row: Vec<(Sample, String)> = Vec::new();
    let (mut kept, mut dropped) = (0, 0);
    for item in items
        .iter()
        .filter(|i| seen.insert(i.scene.object_id.clone()))
    {
        let sample = decode_scene(&item.scene, &item.grasps)?;
        // The same few labels (by index) in every cell of the row: the widest ones, spread
        // out (centres at least 60 px apart), so that they are easy to follow.
        let mut order: Vec<usize> = (0..sample.grasps.len()).collect();
        order.sort_by(|&a, &b| {
            sample.grasps[b]
                .rect
                .width_px
                .total_cmp(&sample.grasps[a].rect.width_px)
        });
        let mut picked: Vec<usize> = Vec::new();
        for i in order {
            let r = sample.grasps[i].rect;
            let far = picked.iter().all(|&j| {
                let q = sample.grasps[j].rect;
                (r.x_px - q.x_px).hypot(r.y_px - q.y_px) > 60.0
            });
            if far && picked.len() < LABELS_PER_VIEW {
                picked.push(i);
            }
        }
        let picked: BTreeSet<u32> = picked.into_iter().map(|i| i as u32).collect();
        let keep = move |i: u32| picked.contains(&i);
        let first = depth_row.is_empty();
        let original = sample.clone().with_grasps_where(&keep);
        if first {
            let d = Sample {
                rgb: depth_image(&original),
                ..original.clone()
            };
            depth_row.push((d, "DEPTH ORIGINAL".into()));
        }
        let short: String = item.scene.object_id.chars().take(8).collect();
        cells.push((original, format!("{short} ORIGINAL")));
        for k in 0..COPIES {
            let a = augment_decoded(&sample, &item.scene.scene_id, &cfg, SEED, k);
            kept += a.sample.grasps.len();
            dropped += a.dropped;
            let p = &a.params;
            let label = format!(
                "#{k} R{:.0} Z{:.2}{}{}",
                p.rotation_rad.to_degrees(),
                p.zoom,
                if p.flip_h { " FH" } else { "" },
                if p.flip_v { " FV" } else { "" },
            );
            let shown = a.sample.with_grasps_where(&keep);
            if first {
                let d = Sample {
                    rgb: depth_image(&shown),
                    ..shown.clone()
                };
                depth_row.push((d, format!("DEPTH #{k}")));
            }
            cells.push((shown, label));
        }
    }
    cells.extend(depth_row);
    let sheet = contact_sheet(&cells, 1 + COPIES as usize, CELL_PX);
    sheet.save(&out)?;
    println!(
        "{} rows × {} cells → {} ({}×{}); over all labels of the copies: {kept} kept, {dropped} dropped",
        cells.len().div_ceil(1 + COPIES as usize),
        1 + COPIES,
        out.display(),
        sheet.width(),
        sheet.height()
    );
    Ok(())
}
