//! `grasp predict`: the on-board use of a trained model. One image (and optionally its depth)
//! in, the top-1 grasp rectangle out, optionally drawn on the image.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use grasp_geom::GraspRect;

#[derive(Debug, clap::Args)]
pub struct PredictArgs {
    /// A checkpoint folder (`model.json` + `model.safetensors`) or a train stage's output folder
    /// (its `checkpoints/best` is used).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The RGB image (PNG or TIFF).
    pub image: PathBuf,
    /// Its depth: a single-channel float32 TIFF in metres, 0 or NaN = invalid (needed by RGB-D
    /// models, ignored by RGB ones).
    pub depth: Option<PathBuf>,
    /// Draw the rectangle (red, the finger pads in blue) on the image and write it here (PNG).
    #[arg(long, value_name = "PNG")]
    pub draw: Option<PathBuf>,
    /// Print the rectangle as one JSON object instead of `name=value` pairs.
    #[arg(long)]
    pub json: bool,
}

fn read_depth(path: &Path, size: (u32, u32)) -> Result<Vec<f32>> {
    let (w, h, mut values) = grasp_ingest::read_tiff_f32(path)?;
    if (w, h) != size {
        bail!(
            "{}: depth is {w}×{h} but the image is {}×{}",
            path.display(),
            size.0,
            size.1
        );
    }
    for v in &mut values {
        if !v.is_finite() || *v < 0.0 {
            *v = 0.0;
        }
    }
    Ok(values)
}

fn rect_line(r: &GraspRect, json: bool) -> String {
    if json {
        serde_json::json!({
            "x_px": r.x_px,
            "y_px": r.y_px,
            "width_px": r.width_px,
            "jaw_px": r.jaw_px,
            "theta_rad": r.theta_rad,
        })
        .to_string()
    } else {
        format!(
            "x_px={:.2} y_px={:.2} width_px={:.2} jaw_px={:.2} theta_rad={:.4} ({:.1}°)",
            r.x_px,
            r.y_px,
            r.width_px,
            r.jaw_px,
            r.theta_rad,
            r.theta_rad.to_degrees()
        )
    }
}

pub fn predict(args: &PredictArgs) -> Result<()> {
    let t = Instant::now();
    let predictor = grasp_train::Predictor::load(&args.checkpoint)
        .with_context(|| format!("loading the checkpoint {}", args.checkpoint.display()))?;
    let load_s = t.elapsed().as_secs_f64();
    let rgb = image::open(&args.image)
        .map_err(grasp_schema::error::Foreign)
        .with_context(|| format!("reading {}", args.image.display()))?
        .to_rgb8();
    let depth = args
        .depth
        .as_deref()
        .map(|p| read_depth(p, rgb.dimensions()))
        .transpose()?;
    let t = Instant::now();
    let rect = predictor
        .predict(&rgb, depth.as_deref())
        .with_context(|| format!("predicting {}", args.image.display()))?;
    let predict_s = t.elapsed().as_secs_f64();
    tracing::info!(
        "checkpoint {} loaded in {:.0} ms; prediction in {:.1} ms on {} threads; peak RSS {} MiB",
        predictor.dir().display(),
        load_s * 1e3,
        predict_s * 1e3,
        rayon::current_num_threads(),
        super::bench::peak_rss_mib().unwrap_or(0)
    );
    writeln!(std::io::stdout().lock(), "{}", rect_line(&rect, args.json))?;
    if let Some(out) = &args.draw {
        let grid = grasp_report::plot::ImageGrid {
            title: format!(
                "{} (prediction red, pads blue)",
                args.image.file_name().unwrap_or_default().to_string_lossy()
            ),
            tiles: vec![grasp_report::plot::Tile {
                image: rgb,
                label: vec![rect_line(&rect, false)],
                gt: Vec::new(),
                preds: vec![rect],
                verdict: None,
            }],
            tile_px: 640,
            columns: 1,
        };
        grid.write_png(out)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}
