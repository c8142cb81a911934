//! grasp-ingest: readers of the public grasp datasets into the unified grasp schema.
//!
//! [`ingest`] lists the items of a dataset root (sorted, deterministic), decodes them in
//! parallel chunks of [`IngestOptions::batch_size`] items (rayon, all cores of the global pool)
//! and hands each chunk, in order, to a sink. Memory is bounded by one chunk, whatever the
//! dataset size. Each item becomes one [`IngestItem`]: a [`SceneRecord`] and its
//! [`GraspRecord`]s, following the conventions of `schemas/README.md` (θ counter-clockwise on
//! screen from image +x, wrapped to [−π/2, π/2); `width_px` = opening, `jaw_px` = pad size;
//! depth in metres through [`grasp_schema::encode_depth_m`], 0 = invalid).
//!
//! Readers (see each module for the files it reads):
//! - [`cornell`]: Cornell Grasping Dataset (`NN/pcdXXXXr.png`, `cpos`/`cneg` rectangles,
//!   generated `d.tiff` or the ASCII PCD point cloud, background images).
//! - [`jacquard`]: Jacquard (`<object>/<i>_<object>_{RGB.png,perfect_depth.tiff,…}`).
//! - [`graspnet`]: GraspNet-1Billion frames (`scene_XXXX/<camera>/{rgb,depth,label,meta,rect}`),
//!   and the flat single-frame layout of the graspnet-baseline example.
//!
//! Bad items (a corrupt image, an unreadable TIFF, a malformed label line) are skipped and
//! listed in [`IngestSummary::skipped_items`] with a reason naming the file (and line); rectangles
//! with non-finite values are dropped and counted in [`IngestSummary::skipped_rectangles`].
//! Only errors that make the whole root unusable (missing root, no items, unreadable folder,
//! malformed `backgroundMapping.txt`) and sink errors end [`ingest`] with `Err`.
//!
//! Paths stored in the records (`source_path`, `Image::path`) are relative, with `/`
//! separators, to the folder above the item's own folder: Cornell `NN/pcdXXXXr.png`, Jacquard
//! `<object_id>/<file>`, GraspNet `scene_XXXX/<camera>/rgb/NNNN.png` (flat GraspNet layout:
//! `<frame folder>/color.png`). So ids do not depend on how deep the given root is (they equal
//! the path relative to the root when the root is the folder holding the item folders: `Samples`
//! for Jacquard, `scenes` for GraspNet). `scene_id` =
//! `content_id([format name, that relative rgb path])`, plus the object id for GraspNet's
//! per-object scenes.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use grasp_schema::{GraspRecord, SceneRecord};
use rayon::prelude::*;

pub mod color;
pub mod cornell;
mod error;
pub mod graspnet;
pub mod jacquard;
mod raster;
pub mod rect;
pub mod split;
pub mod stage;
mod walk;

pub use error::IngestError;
pub use raster::read_tiff_f32;

/// A dataset format: the `format` of an `ingest` stage.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
#[schemars(rename = "DatasetFormat")]
pub enum Format {
    /// Cornell Grasping Dataset.
    Cornell,
    /// Jacquard.
    Jacquard,
    /// GraspNet-1Billion (also spelt `graspnet-1billion` or `graspnet1billion`).
    #[serde(alias = "graspnet-1billion", alias = "graspnet1billion")]
    GraspNet,
}

impl Format {
    /// The name used in `scenes.source` and in `scene_id`: `cornell`, `jacquard`, `graspnet`
    /// (the serde name, so the `format` of an `ingest` stage).
    pub fn name(self) -> &'static str {
        match self {
            Format::Cornell => "cornell",
            Format::Jacquard => "jacquard",
            Format::GraspNet => "graspnet",
        }
    }

    /// All formats.
    pub const ALL: [Format; 3] = [Format::Cornell, Format::Jacquard, Format::GraspNet];
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What to do with the pixels outside the object.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Background {
    /// Keep the image as it is.
    #[default]
    Include,
    /// Zero rgb and depth outside the object mask (Jacquard `_mask.png`, GraspNet label mask
    /// or workspace mask, Cornell background difference: see the `cornell` module).
    Remove,
}

/// Colour space of the stored `rgb` image. The PNG always has three 8-bit channels; with
/// `yuv` or `hsv` they hold the converted channels (see the `color` module).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ColorSpace {
    /// Keep RGB (the original PNG bytes when nothing else changes).
    #[default]
    Rgb,
    /// BT.601 full-range Y, Cb, Cr (`color::rgb_to_yuv`).
    Yuv,
    /// OpenCV 8-bit HSV, H in 0..180 (`color::rgb_to_hsv`).
    Hsv,
}

/// Which Jacquard depth image to read.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum JacquardDepth {
    /// `_perfect_depth.tiff`, rendered (`depth_kind` = `camera_z`).
    #[default]
    Perfect,
    /// `_stereo_depth.tiff`, simulated stereo; its −1 holes become 0 (`depth_kind` = `stereo`).
    Stereo,
}

/// Options of [`ingest`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IngestOptions {
    /// Keep or remove the background.
    pub background: Background,
    /// Colour space of the stored rgb image.
    pub color_space: ColorSpace,
    /// Items decoded in parallel per chunk (and handed to the sink together); 0 counts as 1.
    /// For GraspNet an item is a frame, which gives one scene per object, each with its own
    /// copy of the frame's rgb and depth (about 5 MB for 1280×720), so a chunk of 32 frames of
    /// 9 objects holds about 1.5 GB: use a smaller batch there.
    pub batch_size: usize,
    /// Which Jacquard depth to read (ignored by the other formats).
    pub jacquard_depth: JacquardDepth,
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions {
            background: Background::Include,
            color_space: ColorSpace::Rgb,
            batch_size: 32,
            jacquard_depth: JacquardDepth::Perfect,
        }
    }
}

/// One decoded scene and its grasp rectangles (`grasp_index` 0.., in file order).
#[derive(Debug, Clone, PartialEq)]
pub struct IngestItem {
    pub scene: SceneRecord,
    pub grasps: Vec<GraspRecord>,
}

/// An item that was skipped, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// The file at fault.
    pub path: PathBuf,
    /// 1-based line in that file, where there is one.
    pub line: Option<usize>,
    /// The error message; it names the file (and line).
    pub reason: String,
}

impl From<&IngestError> for Skipped {
    fn from(err: &IngestError) -> Self {
        Skipped {
            path: err.path().map(Path::to_path_buf).unwrap_or_default(),
            line: err.line(),
            reason: err.to_string(),
        }
    }
}

/// What [`ingest`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct IngestSummary {
    /// Scenes handed to the sink.
    pub scenes: usize,
    /// Grasp rectangles handed to the sink.
    pub grasps: usize,
    /// Items skipped as a whole, in listing order.
    pub skipped_items: Vec<Skipped>,
    /// Rectangles dropped inside otherwise good items: non-finite values (`NaN NaN` vertices),
    /// or GraspNet rectangles whose object has no pixel in the label image.
    pub skipped_rectangles: usize,
    /// Items kept with a caveat, e.g. `Background::Remove` asked for but no mask or background
    /// image available for the item (it is then kept unmasked). Each names the file.
    pub warnings: Vec<String>,
}

/// The output of decoding one listed item.
#[derive(Debug, Default)]
pub(crate) struct Decoded {
    pub items: Vec<IngestItem>,
    pub skipped_rectangles: usize,
    pub warnings: Vec<String>,
}

/// A sink for [`ingest`]: receives each chunk of decoded items, in order.
pub type Sink<'a> = dyn FnMut(Vec<IngestItem>) -> Result<(), IngestError> + 'a;

enum Listed {
    Cornell(cornell::Listing),
    Jacquard(Vec<jacquard::View>),
    GraspNet(Vec<graspnet::Frame>),
}

impl Listed {
    fn len(&self) -> usize {
        match self {
            Listed::Cornell(l) => l.items.len(),
            Listed::Jacquard(v) => v.len(),
            Listed::GraspNet(v) => v.len(),
        }
    }

    fn decode(&self, i: usize, options: &IngestOptions) -> Result<Decoded, IngestError> {
        match self {
            Listed::Cornell(l) => cornell::decode(l, i, options),
            Listed::Jacquard(v) => jacquard::decode(&v[i], options),
            Listed::GraspNet(v) => graspnet::decode(&v[i], options),
        }
    }
}

/// Lists the items of a dataset root (sorted, deterministic), then decodes them in parallel
/// chunks (rayon) of `options.batch_size` and hands each non-empty chunk, in order, to `sink`.
/// Memory is bounded by one chunk regardless of dataset size.
///
/// Returns `Err` when the root is missing or unusable (no items of the format, an unreadable
/// folder, a malformed Cornell `backgroundMapping.txt` with `Background::Remove`) or when the
/// sink fails; bad items are skipped and reported in the summary.
pub fn ingest(
    format: Format,
    root: &Path,
    options: &IngestOptions,
    sink: &mut Sink<'_>,
) -> Result<IngestSummary, IngestError> {
    if !root.is_dir() {
        return Err(IngestError::MissingRoot {
            path: root.to_path_buf(),
        });
    }
    let listed = match format {
        Format::Cornell => Listed::Cornell(cornell::list(root, options)?),
        Format::Jacquard => Listed::Jacquard(jacquard::list(root)?),
        Format::GraspNet => Listed::GraspNet(graspnet::list(root)?),
    };
    if listed.len() == 0 {
        return Err(IngestError::NoItems {
            format,
            root: root.to_path_buf(),
        });
    }
    let batch = options.batch_size.max(1);
    let mut summary = IngestSummary::default();
    let indices: Vec<usize> = (0..listed.len()).collect();
    for chunk in indices.chunks(batch) {
        let results: Vec<Result<Decoded, IngestError>> = chunk
            .par_iter()
            .map(|&i| listed.decode(i, options))
            .collect();
        let mut out = Vec::new();
        for result in results {
            match result {
                Ok(decoded) => {
                    summary.skipped_rectangles += decoded.skipped_rectangles;
                    summary.warnings.extend(decoded.warnings);
                    out.extend(decoded.items);
                }
                Err(err) => summary.skipped_items.push(Skipped::from(&err)),
            }
        }
        summary.scenes += out.len();
        summary.grasps += out.iter().map(|item| item.grasps.len()).sum::<usize>();
        if !out.is_empty() {
            sink(out)?;
        }
    }
    Ok(summary)
}

/// Collects every item of a (small) dataset in memory: [`ingest`] with a sink that keeps all.
pub fn ingest_all(
    format: Format,
    root: &Path,
    options: &IngestOptions,
) -> Result<(Vec<IngestItem>, IngestSummary), IngestError> {
    let mut all = Vec::new();
    let summary = ingest(format, root, options, &mut |chunk| {
        all.extend(chunk);
        Ok(())
    })?;
    Ok((all, summary))
}

/// Result of [`bench_jacquard`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchResult {
    /// Views decoded over all repeats.
    pub views: usize,
    /// Wall time over all repeats, seconds.
    pub seconds: f64,
}

impl BenchResult {
    /// Views per second.
    pub fn views_per_s(&self) -> f64 {
        if self.seconds > 0.0 {
            self.views as f64 / self.seconds
        } else {
            0.0
        }
    }
}

/// Times [`ingest`] of a Jacquard root `repeats` times (at least once) with default options
/// on the global rayon pool (all cores); decoded items are dropped as they come.
pub fn bench_jacquard(root: &Path, repeats: usize) -> Result<BenchResult, IngestError> {
    let options = IngestOptions::default();
    let start = Instant::now();
    let mut views = 0;
    for _ in 0..repeats.max(1) {
        let summary = ingest(Format::Jacquard, root, &options, &mut |chunk| {
            drop(chunk);
            Ok(())
        })?;
        views += summary.scenes;
    }
    Ok(BenchResult {
        views,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// A scene with the fields every reader sets; the optional ones start empty.
pub(crate) fn base_scene(
    format: Format,
    scene_id: String,
    object_id: String,
    size_px: (u32, u32),
    rgb: grasp_schema::Image,
    source_path: String,
) -> SceneRecord {
    SceneRecord::new(
        scene_id,
        format.name().to_owned(),
        object_id,
        size_px,
        rgb,
        source_path,
    )
}

/// The grasp records of a scene, `grasp_index` in the given order.
pub(crate) fn grasp_records(
    scene_id: &str,
    rects: &[(rect::GraspRect, bool, Option<f64>)],
    label_source: &str,
) -> Vec<GraspRecord> {
    rects
        .iter()
        .enumerate()
        .map(|(i, (r, success, score))| GraspRecord {
            scene_id: scene_id.to_owned(),
            grasp_index: u32::try_from(i).expect("fewer than 2^32 grasps per scene"),
            x_px: r.x_px,
            y_px: r.y_px,
            width_px: r.width_px,
            jaw_px: r.jaw_px,
            theta_rad: r.theta_rad,
            success: *success,
            label_source: label_source.to_owned(),
            score: *score,
            trial: None,
        })
        .collect()
}

/// `scene_id` = `content_id` of the format name, the relative rgb path and, where given, the
/// object id.
pub(crate) fn scene_id(format: Format, rel: &str, object: Option<&str>) -> String {
    match object {
        Some(o) => {
            grasp_schema::content_id(&[format.name().as_bytes(), rel.as_bytes(), o.as_bytes()])
        }
        None => grasp_schema::content_id(&[format.name().as_bytes(), rel.as_bytes()]),
    }
}

/// A text file as UTF-8.
pub(crate) fn read_text(path: &Path) -> Result<String, IngestError> {
    let bytes = raster::read(path)?;
    String::from_utf8(bytes).map_err(|e| IngestError::invalid(path, format!("not UTF-8 text: {e}")))
}

/// Relative path of `path` under `base`, with `/` separators (the whole path if it is not
/// under `base`).
pub(crate) fn rel_string(path: &Path, base: &Path) -> String {
    let rel = path.strip_prefix(base).unwrap_or(path);
    let parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    parts.join("/")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Round-trips `v` through YAML and JSON: written as `name`, read back as `v`.
    fn round_trip<T>(v: T, name: &str)
    where
        T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + fmt::Debug + Copy,
    {
        let yaml = serde_yaml_ng::to_string(&v).unwrap();
        assert_eq!(yaml.trim_end(), name, "{v:?}");
        assert_eq!(serde_yaml_ng::from_str::<T>(&yaml).unwrap(), v);
        assert_eq!(serde_json::to_value(v).unwrap(), serde_json::json!(name));
    }

    /// Every variant of every choice, under the name pipelines spell it with (the exhaustive
    /// matches fail to compile when a variant is added without its name here).
    #[test]
    fn every_choice_round_trips_through_yaml() {
        for f in Format::ALL {
            let name = match f {
                Format::Cornell => "cornell",
                Format::Jacquard => "jacquard",
                Format::GraspNet => "graspnet",
            };
            assert_eq!(f.name(), name);
            assert_eq!(f.to_string(), name);
            round_trip(f, name);
        }
        for b in [Background::Include, Background::Remove] {
            let name = match b {
                Background::Include => "include",
                Background::Remove => "remove",
            };
            round_trip(b, name);
        }
        for c in [ColorSpace::Rgb, ColorSpace::Yuv, ColorSpace::Hsv] {
            let name = match c {
                ColorSpace::Rgb => "rgb",
                ColorSpace::Yuv => "yuv",
                ColorSpace::Hsv => "hsv",
            };
            round_trip(c, name);
        }
        for d in [JacquardDepth::Perfect, JacquardDepth::Stereo] {
            let name = match d {
                JacquardDepth::Perfect => "perfect",
                JacquardDepth::Stereo => "stereo",
            };
            round_trip(d, name);
        }
    }

    #[test]
    fn older_spellings_parse_and_unknown_names_are_named() {
        for alias in ["graspnet-1billion", "graspnet1billion"] {
            assert_eq!(
                serde_yaml_ng::from_str::<Format>(alias).unwrap(),
                Format::GraspNet
            );
        }
        let err = serde_yaml_ng::from_str::<Format>("ycb").unwrap_err();
        assert!(err.to_string().contains("unknown variant `ycb`"), "{err}");
        let err = serde_yaml_ng::from_str::<ColorSpace>("lab").unwrap_err();
        assert!(
            err.to_string()
                .contains("unknown variant `lab`, expected one of `rgb`, `yuv`, `hsv`"),
            "{err}"
        );
    }

    #[test]
    fn defaults() {
        let o = IngestOptions::default();
        assert_eq!(o.batch_size, 32);
        assert_eq!(o.background, Background::Include);
        assert_eq!(o.color_space, ColorSpace::Rgb);
        assert_eq!(o.jacquard_depth, JacquardDepth::Perfect);
    }

    #[test]
    fn rel_string_uses_slashes() {
        assert_eq!(
            rel_string(Path::new("/a/b/c/d.png"), Path::new("/a/b")),
            "c/d.png"
        );
        assert_eq!(rel_string(Path::new("x/y"), Path::new("/z")), "x/y");
    }
}
