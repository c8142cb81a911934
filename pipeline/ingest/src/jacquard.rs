//! Jacquard reader.
//!
//! Layout: `<object_id>/<i>_<object_id>_RGB.png` with, per view, `_perfect_depth.tiff`,
//! `_stereo_depth.tiff`, `_mask.png` and `_grasps.txt`. Views are found recursively under the
//! root (the root may be the `Samples` folder or any parent), one per `_RGB.png`, sorted by
//! folder, object id and view index.
//!
//! Per view:
//! - `rgb` = the `_RGB.png` bytes as they are (re-encoded only for a colour-space conversion or
//!   background removal);
//! - `mask` = `_mask.png` (object = non-zero), kept as is when it is 8-bit grey;
//! - depth = `_perfect_depth.tiff` (float32 metres, `depth_kind` `camera_z`) or, with
//!   [`crate::JacquardDepth::Stereo`], `_stereo_depth.tiff` (−1 holes → 0, `depth_kind`
//!   `stereo`); a missing depth file gives no depth (and a warning);
//! - grasps = every line of `_grasps.txt` (`x;y;theta;w;h`, CRLF or LF), each its own
//!   rectangle (several jaw sizes of one grasp stay separate rows), θ = wrap(−theta·π/180),
//!   `width_px` = w, `jaw_px` = h, success = true, `label_source` = `dataset`; no file = no grasps;
//! - `object_id` = the object folder's name (from the file name);
//! - paths relative to the folder that holds the object folders (`<object_id>/<file>`).
//!
//! A malformed line skips the view (the reason names file and line); a line with a non-finite
//! value is dropped and counted as a skipped rectangle.

use std::path::{Path, PathBuf};

use grasp_schema::{Image, encode_depth_m};

use crate::rect::{GraspRect, from_jacquard};
use crate::{
    Background, Decoded, Format, IngestError, IngestItem, IngestOptions, JacquardDepth, raster,
    rel_string, walk,
};

/// One listed Jacquard view.
#[derive(Debug, Clone)]
pub(crate) struct View {
    rgb: PathBuf,
    /// `<dir>/<i>_<object_id>`: the common prefix of the view's files.
    prefix: String,
    object_id: String,
    index: u64,
}

/// Parses `<i>_<object_id>_RGB.png`.
fn parse_name(name: &str) -> Option<(u64, &str)> {
    let stem = name.strip_suffix("_RGB.png")?;
    let (index, object) = stem.split_once('_')?;
    if object.is_empty() || index.is_empty() || !index.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((index.parse().ok()?, object))
}

pub(crate) fn list(root: &Path) -> Result<Vec<View>, IngestError> {
    let mut views: Vec<View> = walk::files(root)?
        .into_iter()
        .filter_map(|path| {
            let name = walk::name(&path);
            let (index, object) = parse_name(name)?;
            let object_id = object.to_owned();
            let stem = name.strip_suffix("_RGB.png")?;
            let prefix = path
                .parent()
                .unwrap_or(Path::new(""))
                .join(stem)
                .to_string_lossy()
                .into_owned();
            Some(View {
                rgb: path,
                prefix,
                object_id,
                index,
            })
        })
        .collect();
    views.sort_by(|a, b| {
        (a.rgb.parent(), &a.object_id, a.index).cmp(&(b.rgb.parent(), &b.object_id, b.index))
    });
    Ok(views)
}

/// Parses a `_grasps.txt` file: one `x;y;theta;w;h` per line (blank lines ignored, `\r`
/// trimmed). Returns the rectangles in file order and the number of lines dropped for a
/// non-finite value. A line that is not five numbers is an error naming `path` and the line.
pub fn parse_grasps(path: &Path, text: &str) -> Result<(Vec<GraspRect>, usize), IngestError> {
    let mut rects = Vec::new();
    let mut dropped = 0;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(';').map(str::trim).collect();
        let values: Option<Vec<f64>> = if fields.len() == 5 {
            fields.iter().map(|f| f.parse::<f64>().ok()).collect()
        } else {
            None
        };
        let Some(v) = values else {
            return Err(IngestError::line_err(
                path,
                i + 1,
                format!("expected `x;y;theta;w;h` (five numbers), found `{line}`"),
            ));
        };
        let r = from_jacquard(v[0], v[1], v[2], v[3], v[4]);
        if r.is_finite() {
            rects.push(r);
        } else {
            dropped += 1;
        }
    }
    Ok((rects, dropped))
}

pub(crate) fn decode(view: &View, options: &IngestOptions) -> Result<Decoded, IngestError> {
    let base = view
        .rgb
        .parent()
        .and_then(Path::parent)
        .unwrap_or(Path::new(""));
    let file = |suffix: &str| PathBuf::from(format!("{}{suffix}", view.prefix));
    let rel = rel_string(&view.rgb, base);
    let mut out = Decoded::default();

    let rgb = raster::read_png(&view.rgb)?;
    let size = (rgb.width(), rgb.height());

    let mask_path = file("_mask.png");
    let mask = if mask_path.is_file() {
        let png = raster::read_png(&mask_path)?;
        raster::check_size(&mask_path, "mask", (png.width(), png.height()), size)?;
        Some(raster::mask_from_png(&mask_path, png)?)
    } else {
        None
    };

    let (depth_path, depth_kind) = match options.jacquard_depth {
        JacquardDepth::Perfect => (file("_perfect_depth.tiff"), "camera_z"),
        JacquardDepth::Stereo => (file("_stereo_depth.tiff"), "stereo"),
    };
    let mut depth = if depth_path.is_file() {
        let (w, h, values) = raster::read_tiff_f32(&depth_path)?;
        raster::check_size(&depth_path, "depth", (w, h), size)?;
        Some(values)
    } else {
        out.warnings.push(format!(
            "`{}`: missing, the view has no depth",
            depth_path.display()
        ));
        None
    };

    let grasps_path = file("_grasps.txt");
    let rects = if grasps_path.is_file() {
        let text = crate::read_text(&grasps_path)?;
        let (rects, dropped) = parse_grasps(&grasps_path, &text)?;
        out.skipped_rectangles += dropped;
        rects
    } else {
        Vec::new()
    };

    let fg = mask.as_ref().map(|(fg, _)| fg.as_slice());
    if options.background == Background::Remove {
        match fg {
            Some(fg) => {
                if let Some(d) = depth.as_mut() {
                    raster::zero_outside(d, fg);
                }
            }
            None => out.warnings.push(format!(
                "`{}`: no mask, background not removed",
                view.rgb.display()
            )),
        }
    }
    let rgb_bytes = raster::finish_rgb(&view.rgb, rgb, fg, options)?;

    let scene_id = crate::scene_id(Format::Jacquard, &rel, None);
    let mut scene = crate::base_scene(
        Format::Jacquard,
        scene_id.clone(),
        view.object_id.clone(),
        size,
        Image::png(rgb_bytes, Some(rel.clone())),
        rel,
    );
    if let Some((_, bytes)) = mask {
        scene.mask = Some(Image::png(bytes, Some(rel_string(&mask_path, base))));
    }
    if let Some(d) = depth {
        scene.depth_m = Some(encode_depth_m(&d));
        scene.depth_kind = Some(depth_kind.to_owned());
    }
    let labelled: Vec<(GraspRect, bool, Option<f64>)> =
        rects.into_iter().map(|r| (r, true, None)).collect();
    let grasps = crate::grasp_records(&scene_id, &labelled, "dataset");
    out.items.push(IngestItem { scene, grasps });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert_eq!(parse_name("0_abc_RGB.png"), Some((0, "abc")));
        assert_eq!(parse_name("12_a_b_RGB.png"), Some((12, "a_b")));
        assert_eq!(parse_name("x_abc_RGB.png"), None);
        assert_eq!(parse_name("0_abc_mask.png"), None);
        assert_eq!(parse_name("0__RGB.png"), None);
    }

    #[test]
    fn grasp_lines() {
        let p = Path::new("g.txt");
        let text = "470.14815;253.89551;68.2615;25.5;25.6211\r\n\r\n1;2;nan;3;4\r\n5;6;-30;7;8\r\n";
        let (rects, dropped) = parse_grasps(p, text).unwrap();
        assert_eq!(dropped, 1);
        assert_eq!(rects.len(), 2);
        assert_eq!(
            (
                rects[0].x_px,
                rects[0].y_px,
                rects[0].width_px,
                rects[0].jaw_px
            ),
            (470.14815, 253.89551, 25.5, 25.6211)
        );
        assert!((rects[0].theta_rad + 68.2615f64.to_radians()).abs() < 1e-12);
        assert!((rects[1].theta_rad - 30f64.to_radians()).abs() < 1e-12);

        let err = parse_grasps(p, "1;2;3;4;5\n1;2;3;4\n").unwrap_err();
        assert_eq!(err.line(), Some(2));
        assert!(err.to_string().contains("g.txt"), "{err}");
        assert!(err.to_string().contains("line 2"), "{err}");
    }
}
