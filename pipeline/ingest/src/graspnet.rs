//! GraspNet-1Billion reader (per-frame files).
//!
//! Two layouts are found recursively under the root, one item per frame, sorted by path:
//!
//! **Original** `scene_XXXX/<camera>/{rgb,depth,label,meta,rect}/NNNN.{png,png,png,mat,npy}`
//! (a frame = an `rgb/NNNN.png` with a `depth/NNNN.png` beside its folder):
//! - depth: uint16 PNG, metres = value / `factor_depth` of `meta/NNNN.mat` (`depth_kind`
//!   `camera_z`, 0 = invalid); intrinsics fx, fy, cx, cy from meta `intrinsic_matrix`. Without a
//!   meta file: intrinsics from `<camera>/camK.npy` and `factor_depth` = 1000 (depth in mm).
//! - `world_from_camera` = `cam0_wrt_table.npy · camera_poses.npy[NNNN]` (camera → table frame,
//!   as graspnetAPI aligns point clouds) when both files are in `<camera>/`.
//! - label PNG (0 = background, v = object id + 1, the values of meta `cls_indexes`): **one
//!   scene per object** with pixels in the frame, in increasing label order; its `mask` is that
//!   object's pixels (8-bit grey, 255), its `object_id` the 0-based GraspNet object id as three
//!   digits (`000`…`087`, as the model folders are named). With [`crate::Background::Remove`],
//!   rgb and depth outside the object are zeroed; with `Include` they are the whole frame.
//! - `rect/NNNN.npy`: N×7 float rows (centre x, y; open point x, y; height; score; object id)
//!   per the graspnetAPI docs. The opening axis runs from the centre to the open point:
//!   θ from it, `width_px` = 2·|open − centre|, `jaw_px` = height, `score` = score, success =
//!   true, `label_source` = `dataset`. A row goes to the scene of object id (= label − 1); a row
//!   whose object has no pixel in the label image, or with a non-finite value, is dropped and
//!   counted as a skipped rectangle.
//! - without a label file (or with no object pixel): one scene for the frame, `object_id` =
//!   `scene_XXXX/<camera>/NNNN`, every rectangle on it.
//! - paths are relative to the folder holding `scene_XXXX`.
//!
//! **Flat** (graspnet-baseline `doc/example_data`): a folder with `color.png`, `depth.png`,
//! `meta.mat` and optionally `workspace_mask.png`: one scene for the frame, `object_id` = the
//! folder's name, no grasps, intrinsics and `factor_depth` from `meta.mat`, `mask` = the
//! workspace mask (as 8-bit grey; with `Remove` rgb/depth outside it are zeroed). Paths are
//! relative to the folder above the frame folder (`example_data/color.png`).

use std::path::{Path, PathBuf};

use grasp_schema::{Image, SceneRecord, encode_depth_m};
use image::DynamicImage;
use ndarray::ArrayD;
use ndarray_npy::ReadNpyExt;

use crate::rect::{GraspRect, from_graspnet};
use crate::{
    Background, ColorSpace, Decoded, Format, IngestError, IngestItem, IngestOptions, color, raster,
    rel_string, walk,
};

/// One listed frame.
#[derive(Debug, Clone)]
pub(crate) struct Frame {
    rgb: PathBuf,
    /// Base of the stored relative paths.
    base: PathBuf,
    layout: Layout,
}

#[derive(Debug, Clone)]
enum Layout {
    /// `dir/{color,depth,workspace_mask}.png`, `dir/meta.mat`; `frame_id` = object id.
    Flat { dir: PathBuf, frame_id: String },
    /// `camera/<kind>/<stem>.<ext>`.
    Original { camera: PathBuf, stem: String },
}

pub(crate) fn list(root: &Path) -> Result<Vec<Frame>, IngestError> {
    let mut frames = Vec::new();
    for path in walk::files(root)? {
        let name = walk::name(&path);
        let Some(dir) = path.parent() else { continue };
        if name == "color.png" && dir.join("depth.png").is_file() {
            frames.push(Frame {
                rgb: path.clone(),
                base: dir.parent().unwrap_or(root).to_path_buf(),
                layout: Layout::Flat {
                    dir: dir.to_path_buf(),
                    frame_id: walk::name(dir).to_owned(),
                },
            });
            continue;
        }
        let Some(stem) = name.strip_suffix(".png") else {
            continue;
        };
        if walk::name(dir) != "rgb" || stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit())
        {
            continue;
        }
        let Some(camera) = dir.parent() else { continue };
        if !camera.join("depth").join(name).is_file() {
            continue;
        }
        let base = camera
            .parent()
            .and_then(Path::parent)
            .unwrap_or(root)
            .to_path_buf();
        frames.push(Frame {
            rgb: path.clone(),
            base,
            layout: Layout::Original {
                camera: camera.to_path_buf(),
                stem: stem.to_owned(),
            },
        });
    }
    frames.sort_by(|a, b| a.rgb.cmp(&b.rgb));
    Ok(frames)
}

/// What `meta.mat` gives.
#[derive(Debug, Clone, PartialEq)]
pub struct Meta {
    /// Depth units per metre (1000 for the RealSense/Kinect PNGs).
    pub factor_depth: f64,
    /// `intrinsic_matrix` as (fx, fy, cx, cy), where present.
    pub intrinsics: Option<[f64; 4]>,
    /// `cls_indexes` (label values of the objects in the frame), where present.
    pub cls_indexes: Vec<i64>,
}

fn mat_values(array: &matfile::Array) -> Vec<f64> {
    use matfile::NumericData as N;
    match array.data() {
        N::Int8 { real, .. } => real.iter().map(|&v| f64::from(v)).collect(),
        N::UInt8 { real, .. } => real.iter().map(|&v| f64::from(v)).collect(),
        N::Int16 { real, .. } => real.iter().map(|&v| f64::from(v)).collect(),
        N::UInt16 { real, .. } => real.iter().map(|&v| f64::from(v)).collect(),
        N::Int32 { real, .. } => real.iter().map(|&v| f64::from(v)).collect(),
        N::UInt32 { real, .. } => real.iter().map(|&v| f64::from(v)).collect(),
        N::Int64 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        N::UInt64 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        N::Single { real, .. } => real.iter().map(|&v| f64::from(v)).collect(),
        N::Double { real, .. } => real.clone(),
    }
}

/// Reads a GraspNet/YCB-Video style `meta.mat` (MATLAB v5): `factor_depth` (required),
/// `intrinsic_matrix` (3×3, optional) and `cls_indexes` (optional).
pub fn read_meta(path: &Path) -> Result<Meta, IngestError> {
    let bytes = raster::read(path)?;
    let malformed = |message: String| IngestError::Mat {
        path: path.to_path_buf(),
        message,
    };
    // matfile 0.5 panics on some malformed files (a matrix whose dimensions multiply past
    // `i32::MAX` overflows in its `parse_numeric_matrix_subelements`), so its parse runs under
    // `catch_unwind` and a panic is reported as a malformed file.
    let mat = match std::panic::catch_unwind(|| matfile::MatFile::parse(bytes.as_slice())) {
        Ok(parsed) => parsed.map_err(|e| malformed(e.to_string()))?,
        Err(_) => return Err(malformed("malformed MAT-file (the parser failed)".into())),
    };
    let missing = |name: &str| IngestError::Mat {
        path: path.to_path_buf(),
        message: format!("no numeric array `{name}`"),
    };
    let factor = mat
        .find_by_name("factor_depth")
        .map(mat_values)
        .and_then(|v| v.first().copied())
        .ok_or_else(|| missing("factor_depth"))?;
    if !(factor.is_finite() && factor > 0.0) {
        return Err(IngestError::Mat {
            path: path.to_path_buf(),
            message: format!("factor_depth {factor} is not a positive number"),
        });
    }
    let intrinsics = match mat.find_by_name("intrinsic_matrix") {
        None => None,
        Some(k) => {
            let v = mat_values(k);
            if k.size().as_slice() != [3, 3] || v.len() != 9 {
                return Err(IngestError::Mat {
                    path: path.to_path_buf(),
                    message: format!("intrinsic_matrix is {:?}, expected 3×3", k.size()),
                });
            }
            // MATLAB arrays are column-major: (row r, col c) at c·3 + r.
            Some([v[0], v[4], v[6], v[7]])
        }
    };
    let cls_indexes = mat
        .find_by_name("cls_indexes")
        .map(|a| mat_values(a).into_iter().map(|v| v as i64).collect())
        .unwrap_or_default();
    Ok(Meta {
        factor_depth: factor,
        intrinsics,
        cls_indexes,
    })
}

/// A `.npy` of float64 or float32 as (shape, values in logical row-major order).
fn read_npy_f64(path: &Path) -> Result<(Vec<usize>, Vec<f64>), IngestError> {
    let bytes = raster::read(path)?;
    grasp_io::npy::check_npy_sizes(&bytes)
        .map_err(|what| IngestError::invalid(path, format!("cannot read .npy: {what}")))?;
    match ArrayD::<f64>::read_npy(bytes.as_slice()) {
        Ok(a) => Ok((a.shape().to_vec(), a.iter().copied().collect())),
        Err(_) => match ArrayD::<f32>::read_npy(bytes.as_slice()) {
            Ok(a) => Ok((
                a.shape().to_vec(),
                a.iter().map(|&v| f64::from(v)).collect(),
            )),
            Err(source) => Err(IngestError::Npy {
                path: path.to_path_buf(),
                error: source,
            }),
        },
    }
}

/// One row of a `rect/NNNN.npy` file: the rectangle, its score and its object id, or `None`
/// when the row has a non-finite value.
pub type RectRow = Option<(GraspRect, f64, f64)>;

/// Reads a `rect/NNNN.npy` file: rows of (centre x, y, open x, y, height, score, object id).
/// Returns, per row, the rectangle, the score and the object id (`None` when the row has a
/// non-finite value).
pub fn read_rect_npy(path: &Path) -> Result<Vec<RectRow>, IngestError> {
    let (shape, v) = read_npy_f64(path)?;
    let rows = match shape.as_slice() {
        [_, 7] | [0] => v.chunks_exact(7),
        _ => {
            return Err(IngestError::invalid(
                path,
                format!("rectangle array has shape {shape:?}, expected N×7"),
            ));
        }
    };
    Ok(rows
        .map(|r| {
            let rect = from_graspnet(r[0], r[1], r[2], r[3], r[4]);
            (rect.is_finite() && r[5].is_finite() && r[6].is_finite()).then_some((rect, r[5], r[6]))
        })
        .collect())
}

/// A 16-bit depth PNG as raw values.
fn read_depth_png(path: &Path, size: (u32, u32)) -> Result<Vec<u16>, IngestError> {
    let png = raster::read_png(path)?;
    raster::check_size(path, "depth", (png.width(), png.height()), size)?;
    match png.image {
        DynamicImage::ImageLuma16(img) => Ok(img.into_raw()),
        other => Err(IngestError::invalid(
            path,
            format!(
                "expected a 16-bit grey depth PNG, found {:?}",
                other.color()
            ),
        )),
    }
}

/// A label PNG (8- or 16-bit grey) as values.
fn read_label_png(path: &Path, size: (u32, u32)) -> Result<Vec<u16>, IngestError> {
    let png = raster::read_png(path)?;
    raster::check_size(path, "label", (png.width(), png.height()), size)?;
    match png.image {
        DynamicImage::ImageLuma8(img) => Ok(img.into_raw().into_iter().map(u16::from).collect()),
        DynamicImage::ImageLuma16(img) => Ok(img.into_raw()),
        other => Err(IngestError::invalid(
            path,
            format!("expected a grey label PNG, found {:?}", other.color()),
        )),
    }
}

/// `cam0_wrt_table · camera_poses[index]`, row-major, when both files exist.
fn world_from_camera(camera: &Path, index: usize) -> Result<Option<Vec<f64>>, IngestError> {
    let poses_path = camera.join("camera_poses.npy");
    let table_path = camera.join("cam0_wrt_table.npy");
    if !(poses_path.is_file() && table_path.is_file()) {
        return Ok(None);
    }
    let (pshape, poses) = read_npy_f64(&poses_path)?;
    let (tshape, table) = read_npy_f64(&table_path)?;
    if pshape.len() != 3 || pshape[1..] != [4, 4] {
        return Err(IngestError::invalid(
            &poses_path,
            format!("shape {pshape:?}, expected N×4×4"),
        ));
    }
    if tshape != [4, 4] {
        return Err(IngestError::invalid(
            &table_path,
            format!("shape {tshape:?}, expected 4×4"),
        ));
    }
    if index >= pshape[0] {
        return Err(IngestError::invalid(
            &poses_path,
            format!("no pose for frame {index} (the file has {})", pshape[0]),
        ));
    }
    let pose = &poses[index * 16..index * 16 + 16];
    let mut out = vec![0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = (0..4).map(|k| table[r * 4 + k] * pose[k * 4 + c]).sum();
        }
    }
    Ok(Some(out))
}

fn intrinsics_from_camk(path: &Path) -> Result<Option<[f64; 4]>, IngestError> {
    if !path.is_file() {
        return Ok(None);
    }
    let (shape, k) = read_npy_f64(path)?;
    if shape != [3, 3] {
        return Err(IngestError::invalid(
            path,
            format!("shape {shape:?}, expected 3×3"),
        ));
    }
    Ok(Some([k[0], k[4], k[2], k[5]]))
}

/// Shared per-frame data.
struct FrameData {
    rel: String,
    size: (u32, u32),
    /// Original rgb PNG bytes.
    rgb_bytes: Vec<u8>,
    /// RGB8 pixels converted to the colour space, when they must be re-encoded.
    pixels: Option<Vec<u8>>,
    depth: Vec<f32>,
    intrinsics: Option<[f64; 4]>,
    world_from_camera: Option<Vec<f64>>,
}

impl FrameData {
    /// A scene of this frame with an optional object mask.
    fn scene(
        &self,
        frame: &Frame,
        object_id: String,
        scene_id: String,
        mask: Option<(&[bool], Image)>,
        options: &IngestOptions,
    ) -> Result<SceneRecord, IngestError> {
        let remove = options.background == Background::Remove;
        let fg = mask.as_ref().map(|(fg, _)| *fg);
        let rgb_bytes = match (&self.pixels, fg) {
            (Some(px), fg) => {
                let mut px = px.clone();
                if remove && let Some(fg) = fg {
                    for (p, &keep) in px.chunks_exact_mut(3).zip(fg) {
                        if !keep {
                            p.fill(0);
                        }
                    }
                }
                raster::encode_rgb8(&frame.rgb, self.size.0, self.size.1, &px)?
            }
            (None, _) => self.rgb_bytes.clone(),
        };
        let mut depth = self.depth.clone();
        if remove && let Some(fg) = fg {
            raster::zero_outside(&mut depth, fg);
        }
        let mut scene = crate::base_scene(
            Format::GraspNet,
            scene_id,
            object_id,
            self.size,
            Image::png(rgb_bytes, Some(self.rel.clone())),
            self.rel.clone(),
        );
        scene.mask = mask.map(|(_, image)| image);
        scene.depth_m = Some(encode_depth_m(&depth));
        scene.depth_kind = Some("camera_z".to_owned());
        if let Some([fx, fy, cx, cy]) = self.intrinsics {
            scene.fx = Some(fx);
            scene.fy = Some(fy);
            scene.cx = Some(cx);
            scene.cy = Some(cy);
        }
        scene.world_from_camera.clone_from(&self.world_from_camera);
        Ok(scene)
    }
}

fn load_frame(
    frame: &Frame,
    depth_path: &Path,
    meta_path: &Path,
    options: &IngestOptions,
) -> Result<(FrameData, Meta), IngestError> {
    let rel = rel_string(&frame.rgb, &frame.base);
    let rgb = raster::read_png(&frame.rgb)?;
    let size = (rgb.width(), rgb.height());
    let raw = read_depth_png(depth_path, size)?;
    let meta = if meta_path.is_file() {
        read_meta(meta_path)?
    } else {
        Meta {
            factor_depth: 1000.0,
            intrinsics: None,
            cls_indexes: Vec::new(),
        }
    };
    let depth = raw
        .iter()
        .map(|&v| (f64::from(v) / meta.factor_depth) as f32)
        .collect();
    let must_encode =
        options.color_space != ColorSpace::Rgb || options.background == Background::Remove;
    let pixels = must_encode.then(|| {
        let mut px = rgb.image.to_rgb8().into_raw();
        color::convert_in_place(&mut px, options.color_space);
        px
    });
    Ok((
        FrameData {
            rel,
            size,
            rgb_bytes: rgb.bytes,
            pixels,
            depth,
            intrinsics: meta.intrinsics,
            world_from_camera: None,
        },
        meta,
    ))
}

pub(crate) fn decode(frame: &Frame, options: &IngestOptions) -> Result<Decoded, IngestError> {
    match &frame.layout {
        Layout::Flat { dir, frame_id } => decode_flat(frame, dir, frame_id, options),
        Layout::Original { camera, stem } => decode_original(frame, camera, stem, options),
    }
}

fn decode_flat(
    frame: &Frame,
    dir: &Path,
    frame_id: &str,
    options: &IngestOptions,
) -> Result<Decoded, IngestError> {
    let mut out = Decoded::default();
    let (data, _) = load_frame(
        frame,
        &dir.join("depth.png"),
        &dir.join("meta.mat"),
        options,
    )?;
    let mask_path = dir.join("workspace_mask.png");
    let mask = if mask_path.is_file() {
        let png = raster::read_png(&mask_path)?;
        raster::check_size(
            &mask_path,
            "workspace mask",
            (png.width(), png.height()),
            data.size,
        )?;
        Some(raster::mask_from_png(&mask_path, png)?)
    } else {
        if options.background == Background::Remove {
            out.warnings.push(format!(
                "`{}`: no workspace_mask.png, background not removed",
                frame.rgb.display()
            ));
        }
        None
    };
    let scene_id = crate::scene_id(Format::GraspNet, &data.rel, None);
    let mask_rel = rel_string(&mask_path, &frame.base);
    let scene = data.scene(
        frame,
        frame_id.to_owned(),
        scene_id,
        mask.as_ref().map(|(fg, bytes)| {
            (
                fg.as_slice(),
                Image::png(bytes.clone(), Some(mask_rel.clone())),
            )
        }),
        options,
    )?;
    out.items.push(IngestItem {
        scene,
        grasps: Vec::new(),
    });
    Ok(out)
}

fn decode_original(
    frame: &Frame,
    camera: &Path,
    stem: &str,
    options: &IngestOptions,
) -> Result<Decoded, IngestError> {
    let mut out = Decoded::default();
    let file = |kind: &str, ext: &str| camera.join(kind).join(format!("{stem}.{ext}"));
    let meta_path = file("meta", "mat");
    let (mut data, _meta) = load_frame(frame, &file("depth", "png"), &meta_path, options)?;
    if !meta_path.is_file() {
        data.intrinsics = intrinsics_from_camk(&camera.join("camK.npy"))?;
    }
    let index: usize = stem
        .parse()
        .map_err(|_| IngestError::invalid(&frame.rgb, "frame number too large"))?;
    data.world_from_camera = world_from_camera(camera, index)?;

    let label_path = file("label", "png");
    let labels = if label_path.is_file() {
        Some(read_label_png(&label_path, data.size)?)
    } else {
        None
    };
    let rect_path = file("rect", "npy");
    let rects = if rect_path.is_file() {
        read_rect_npy(&rect_path)?
    } else {
        Vec::new()
    };

    // Label values present, in increasing order.
    let mut present = vec![false; 1 << 16];
    if let Some(labels) = &labels {
        for &v in labels {
            present[v as usize] = true;
        }
    }
    let objects: Vec<u16> = (1..=u16::MAX).filter(|&v| present[v as usize]).collect();

    let camera_rel = rel_string(camera, &frame.base);
    if objects.is_empty() {
        let object_id = format!("{camera_rel}/{stem}");
        let scene_id = crate::scene_id(Format::GraspNet, &data.rel, None);
        if options.background == Background::Remove {
            out.warnings.push(format!(
                "`{}`: no object in a label image, background not removed",
                frame.rgb.display()
            ));
        }
        let scene = data.scene(frame, object_id, scene_id.clone(), None, options)?;
        let mut labelled = Vec::new();
        for row in rects {
            match row {
                Some((r, score, _)) => labelled.push((r, true, Some(score))),
                None => out.skipped_rectangles += 1,
            }
        }
        let grasps = crate::grasp_records(&scene_id, &labelled, "dataset");
        out.items.push(IngestItem { scene, grasps });
        return Ok(out);
    }

    let labels = labels.expect("objects come from the labels");
    let mut per_object: Vec<Vec<(GraspRect, bool, Option<f64>)>> = vec![Vec::new(); objects.len()];
    for row in rects {
        let Some((r, score, object)) = row else {
            out.skipped_rectangles += 1;
            continue;
        };
        let label = object + 1.0;
        let slot = (label.fract() == 0.0 && (1.0..65536.0).contains(&label))
            .then(|| objects.binary_search(&(label as u16)).ok())
            .flatten();
        match slot {
            Some(k) => per_object[k].push((r, true, Some(score))),
            None => out.skipped_rectangles += 1,
        }
    }
    let label_rel = rel_string(&label_path, &frame.base);
    for (&value, labelled) in objects.iter().zip(per_object) {
        let object_id = format!("{:03}", value - 1);
        let fg: Vec<bool> = labels.iter().map(|&v| v == value).collect();
        let mask_png = raster::encode_l8(
            &label_path,
            data.size.0,
            data.size.1,
            &raster::fg_to_l8(&fg),
        )?;
        let scene_id = crate::scene_id(Format::GraspNet, &data.rel, Some(&object_id));
        let scene = data.scene(
            frame,
            object_id,
            scene_id.clone(),
            Some((&fg, Image::png(mask_png, Some(label_rel.clone())))),
            options,
        )?;
        let grasps = crate::grasp_records(&scene_id, &labelled, "dataset");
        out.items.push(IngestItem { scene, grasps });
    }
    Ok(out)
}
