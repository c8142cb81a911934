//! Bad input never panics (issue 15, part 7): every file the dataset readers read, truncated,
//! mutated or replaced by random bytes (see `io/tests/support/fuzz.rs`), gives an item that
//! reads or an error naming the file, never a panic. The seeds are the real samples of
//! `shared/data` (Cornell images and generated depth, Jacquard views, the GraspNet example
//! frame, a NumPy DEM) and, where no real file exists (Cornell `cpos`/`cneg` labels and point
//! clouds, `backgroundMapping.txt`, GraspNet `rect`/`camK`/pose `.npy` files and label PNGs), the
//! fixtures of `tests/fixtures` and files written like the GraspNet test's.
//!
//! Files are read the way `ingest` reads them: through [`ingest_all`] on a folder holding the
//! item (a skipped item's reason must name the file), or through the public reader
//! ([`read_tiff_f32`], [`graspnet::read_meta`], [`graspnet::read_rect_npy`]).

#[path = "../../io/tests/support/fuzz.rs"]
mod fuzz_support;

use crate::common;

use std::fs;
use std::path::Path;

use fuzz_support::{Edit, Input, Target};
use grasp_ingest::{Background, Format, IngestOptions, graspnet, ingest_all, read_tiff_f32};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/cornell");

/// `ingest_all` of the folder: `Ok` when nothing was skipped, else the first skip reason (or
/// the error that ended the ingest).
fn ingest_dir(format: Format, root: &Path, options: &IngestOptions) -> Result<(), String> {
    let (_, summary) = ingest_all(format, root, options).map_err(|e| e.to_string())?;
    match summary.skipped_items.first() {
        Some(s) => Err(s.reason.clone()),
        None => Ok(()),
    }
}

fn ingest_default(format: Format) -> impl Fn(&Path, &Path) -> Result<(), String> {
    move |root, _| ingest_dir(format, root, &IngestOptions::default())
}

/// A sample file's bytes (`None`: missing, skip; under CI the lookup fails the test).
fn sample(rel: &str) -> Option<Vec<u8>> {
    common::sample_data(rel).map(|p| fs::read(p).unwrap())
}

fn fixture(rel: &str) -> Vec<u8> {
    fs::read(Path::new(FIXTURES).join(rel)).unwrap()
}

fn png_rgb(w: u32, h: u32) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.png");
    common::write_rgb(&p, w, h, |x, y| [x as u8, y as u8, 90]);
    fs::read(p).unwrap()
}

fn png_l8(w: u32, h: u32, f: impl Fn(u32, u32) -> u8) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.png");
    common::write_l8(&p, w, h, f);
    fs::read(p).unwrap()
}

fn png_l16(w: u32, h: u32) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.png");
    common::write_l16(&p, w, h, |x, y| 500 + (x + y) as u16);
    fs::read(p).unwrap()
}

fn npy<A: ndarray_npy::WritableElement, D: ndarray::Dimension>(
    a: &ndarray::Array<A, D>,
) -> Vec<u8> {
    use ndarray_npy::WriteNpyExt;
    let mut out = Vec::new();
    a.write_npy(&mut out).unwrap();
    out
}

// ---- Cornell ----

/// `01/pcd0001cpos.txt` / `cneg` / `02/pcd0002cpos.txt` (fixtures: no real label file exists)
/// beside a small rgb image.
fn cornell_labels() -> Target {
    Target::new("cornell cpos/cneg", ingest_default(Format::Cornell))
        .file("01/pcd0001r.png", &png_rgb(16, 12))
        .seed("01/pcd0001cpos.txt", fixture("01/pcd0001cpos.txt"))
        .seed("01/pcd0001cneg.txt", fixture("01/pcd0001cneg.txt"))
        .seed("01/pcd0001cpos.txt", fixture("02/pcd0002cpos.txt"))
}

/// The ASCII PCD fixture (`01/pcd0001.txt`) beside a 640×480 rgb image.
fn cornell_pcd() -> Target {
    Target::new("cornell pcd", ingest_default(Format::Cornell))
        .file("01/pcd0001r.png", &png_rgb(640, 480))
        .seed("01/pcd0001.txt", fixture("01/pcd0001.txt"))
}

/// The real Cornell images, alone.
fn cornell_png() -> Option<Target> {
    Some(
        Target::new("cornell rgb png", ingest_default(Format::Cornell))
            .seed("01/pcd0100r.png", sample("cornell/01/pcd0100r.png")?)
            .seed("01/pcd0100r.png", sample("cornell/images/pcd0460r.png")?),
    )
}

/// `backgroundMapping.txt` (fixture) with background removal.
fn cornell_background_mapping() -> Target {
    let options = IngestOptions {
        background: Background::Remove,
        ..IngestOptions::default()
    };
    Target::new("cornell backgroundMapping.txt", move |root, _| {
        ingest_dir(Format::Cornell, root, &options)
    })
    .file("01/pcd0001r.png", &png_rgb(16, 12))
    .file("backgrounds/pcdb_0001.png", &png_rgb(16, 12))
    .seed(
        "backgrounds/backgroundMapping.txt",
        fixture("backgrounds/backgroundMapping.txt"),
    )
}

#[test]
fn fuzz_cornell_labels() {
    cornell_labels().fuzz(256);
}

#[test]
fn fuzz_cornell_pcd() {
    cornell_pcd().fuzz(128);
}

#[test]
fn fuzz_cornell_png() {
    if let Some(t) = cornell_png() {
        t.fuzz(128);
    }
}

#[test]
fn fuzz_cornell_background_mapping() {
    cornell_background_mapping().fuzz(128);
}

// ---- Jacquard ----

const JACQUARD: &str = "jacquard/Jacquard_Samples/Samples";
const J_OBJECT: &str = "1d7830c5d0322518d95aa859a460a9ec";

fn jacquard_file(view: u32, suffix: &str) -> Option<Vec<u8>> {
    sample(&format!("{JACQUARD}/{J_OBJECT}/{view}_{J_OBJECT}_{suffix}"))
}

/// Real `_grasps.txt` files beside a small rgb image.
fn jacquard_grasps() -> Option<Target> {
    let rel = format!("{J_OBJECT}/0_{J_OBJECT}_grasps.txt");
    Some(
        Target::new("jacquard _grasps.txt", ingest_default(Format::Jacquard))
            .file(
                &format!("{J_OBJECT}/0_{J_OBJECT}_RGB.png"),
                &png_rgb(16, 16),
            )
            .seed(&rel, jacquard_file(0, "grasps.txt")?)
            .seed(&rel, jacquard_file(1, "grasps.txt")?),
    )
}

/// A real view's `_RGB.png` and `_mask.png` (with the real perfect depth and grasps beside).
fn jacquard_png() -> Option<Target> {
    let rel = |s: &str| format!("{J_OBJECT}/0_{J_OBJECT}_{s}");
    Some(
        Target::new("jacquard rgb/mask png", ingest_default(Format::Jacquard))
            .file(
                &rel("perfect_depth.tiff"),
                &jacquard_file(0, "perfect_depth.tiff")?,
            )
            .file(&rel("grasps.txt"), &jacquard_file(0, "grasps.txt")?)
            .seed(&rel("mask.png"), jacquard_file(0, "mask.png")?)
            .seed(&rel("RGB.png"), jacquard_file(0, "RGB.png")?)
            .also(&[
                &format!("0_{J_OBJECT}_mask.png"),
                &format!("0_{J_OBJECT}_perfect_depth.tiff"),
            ]),
    )
}

/// The real float32 depth TIFFs: Jacquard perfect and stereo (LZW), Cornell (uncompressed).
fn depth_tiff() -> Option<Target> {
    Some(
        Target::new("depth tiff", |_, file| {
            read_tiff_f32(file).map(drop).map_err(|e| e.to_string())
        })
        .seed("d.tiff", jacquard_file(0, "perfect_depth.tiff")?)
        .seed("d.tiff", jacquard_file(1, "stereo_depth.tiff")?)
        .seed("d.tiff", sample("cornell/01/pcd0100d.tiff")?),
    )
}

#[test]
fn fuzz_jacquard_grasps() {
    if let Some(t) = jacquard_grasps() {
        t.fuzz(256);
    }
}

#[test]
fn fuzz_jacquard_png() {
    if let Some(t) = jacquard_png() {
        t.fuzz(128);
    }
}

#[test]
fn fuzz_depth_tiff() {
    if let Some(t) = depth_tiff() {
        t.fuzz(128);
    }
}

// ---- GraspNet ----

const EXAMPLE: &str = "graspnet/doc/example_data";

/// The real example frame (flat layout); each of its four files is fuzzed with the others
/// real.
fn graspnet_flat() -> Option<Target> {
    let f = |name: &str| sample(&format!("{EXAMPLE}/{name}"));
    let mut t = Target::new("graspnet flat frame", ingest_default(Format::GraspNet));
    for name in ["meta.mat", "depth.png", "workspace_mask.png", "color.png"] {
        t = t.seed(&format!("example_data/{name}"), f(name)?);
    }
    Some(t.also(&["depth.png", "workspace_mask.png"]))
}

/// `meta.mat`: the real one and one written like `scipy.io.savemat` (the GraspNet test's
/// writer), read by [`graspnet::read_meta`].
fn graspnet_meta() -> Option<Target> {
    let written = {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.mat");
        common::write_mat(
            &p,
            &[
                ("cls_indexes", &[1, 2], common::MatData::Int64(vec![2, 10])),
                (
                    "intrinsic_matrix",
                    &[3, 3],
                    common::MatData::Double(vec![
                        600.0, 0.0, 0.0, 0.0, 610.0, 0.0, 32.0, 24.0, 1.0,
                    ]),
                ),
                (
                    "factor_depth",
                    &[1, 1],
                    common::MatData::Double(vec![2000.0]),
                ),
            ],
        );
        fs::read(p).unwrap()
    };
    Some(
        Target::new("graspnet meta.mat", |_, file| {
            graspnet::read_meta(file)
                .map(drop)
                .map_err(|e| e.to_string())
        })
        .seed("meta.mat", sample(&format!("{EXAMPLE}/meta.mat"))?)
        .seed("meta.mat", written),
    )
}

/// `rect/NNNN.npy` read by [`graspnet::read_rect_npy`]: a 3×7 float64 and a 2×7 float32
/// array, and the real (120, 70) float32 DEM (a shape error).
fn graspnet_rect_npy() -> Option<Target> {
    let rows = ndarray::Array2::from_shape_fn((3, 7), |(r, c)| (r * 7 + c) as f64 * 1.5);
    let rows32 = rows
        .mapv(|v| v as f32)
        .slice(ndarray::s![..2, ..])
        .to_owned();
    Some(
        Target::new("graspnet rect npy", |_, file| {
            graspnet::read_rect_npy(file)
                .map(drop)
                .map_err(|e| e.to_string())
        })
        .seed("0000.npy", npy(&rows))
        .seed("0000.npy", npy(&rows32))
        .seed(
            "0000.npy",
            sample("terrain/mars_hirise/examples/data/mars_dtm.npy")?,
        ),
    )
}

const GW: u32 = 16;
const GH: u32 = 12;

/// A frame in the original layout (`scene_0001/realsense/{rgb,depth,label,rect}/0000.*`,
/// `camK.npy`, `camera_poses.npy`, `cam0_wrt_table.npy`, no meta), each of its files but
/// the rgb fuzzed with the others intact.
fn graspnet_original() -> Target {
    let cam = "scene_0001/realsense";
    let rect = ndarray::Array2::from_shape_vec(
        (2, 7),
        vec![
            5.0f64, 5.0, 8.0, 1.0, 6.0, 0.9, 1.0, 12.0, 6.0, 12.0, 9.0, 5.0, 0.5, 9.0,
        ],
    )
    .unwrap();
    let camk = ndarray::arr2(&[[500.0f64, 0.0, 7.5], [0.0, 501.0, 5.5], [0.0, 0.0, 1.0]]);
    let poses = ndarray::Array3::<f32>::from_shape_fn(
        (2, 4, 4),
        |(_, i, j)| {
            if i == j { 1.0 } else { 0.0 }
        },
    );
    let table = ndarray::Array2::<f64>::eye(4);
    let label = |x: u32, y: u32| match (x, y) {
        (2..8, 2..8) => 2,
        (10..14, 4..10) => 10,
        _ => 0,
    };
    Target::new("graspnet original layout", ingest_default(Format::GraspNet))
        .file(&format!("{cam}/rgb/0000.png"), &png_rgb(GW, GH))
        .seed(&format!("{cam}/depth/0000.png"), png_l16(GW, GH))
        .seed(&format!("{cam}/label/0000.png"), png_l8(GW, GH, label))
        .seed(&format!("{cam}/rect/0000.npy"), npy(&rect))
        .seed(&format!("{cam}/camK.npy"), npy(&camk))
        .seed(&format!("{cam}/camera_poses.npy"), npy(&poses))
        .seed(&format!("{cam}/cam0_wrt_table.npy"), npy(&table))
}

#[test]
fn fuzz_graspnet_flat() {
    if let Some(t) = graspnet_flat() {
        t.fuzz(96);
    }
}

#[test]
fn fuzz_graspnet_meta() {
    if let Some(t) = graspnet_meta() {
        t.fuzz(256);
    }
}

#[test]
fn fuzz_graspnet_rect_npy() {
    if let Some(t) = graspnet_rect_npy() {
        t.fuzz(256);
    }
}

#[test]
fn fuzz_graspnet_original() {
    graspnet_original().fuzz(128);
}

// ---- baselines and regressions ----

/// Every seed reads as it is: the fuzzed items are set up right, so the mutations reach the
/// parsers.
#[test]
fn seeds_read() {
    // The third label seed (`02/pcd0002cpos.txt`) is the fixture of an incomplete rectangle.
    cornell_labels().first_seeds_read(2);
    cornell_pcd().seeds_read();
    cornell_background_mapping().seeds_read();
    graspnet_original().seeds_read();
    // The DEM seed (the third) is a real .npy but not N×7.
    if let Some(t) = graspnet_rect_npy() {
        t.first_seeds_read(2);
    }
    for t in [
        cornell_png(),
        jacquard_grasps(),
        jacquard_png(),
        depth_tiff(),
        graspnet_flat(),
        graspnet_meta(),
    ]
    .into_iter()
    .flatten()
    {
        t.seeds_read();
    }
}

/// A `.npy` file: header dict `header` (padded as NumPy pads it), then `data`.
fn npy_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.to_owned();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(data);
    out
}

/// Found: a `.npy` header declaring 10¹² × 7 float64 (56 TB) in a file of 56 bytes. ndarray-npy
/// allocates the whole array before reading it, so the allocation failed and aborted the process
/// (not even a panic). The readers now check the declared size against the file first.
#[test]
fn regression_npy_header_declaring_terabytes() {
    let bytes = npy_bytes(
        "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000, 7), }",
        &[0; 56],
    );
    if let Some(t) = graspnet_rect_npy() {
        t.regression(0, &Input::Random(bytes.clone()));
    }
    // camK.npy, camera_poses.npy, cam0_wrt_table.npy go through the same reader.
    graspnet_original().regression(3, &Input::Random(bytes.clone()));
    graspnet_original().regression(4, &Input::Random(bytes));
}

/// Found: matfile 0.5 panics on two kinds of malformed `meta.mat` (debug builds; release builds
/// wrap and read garbage): a matrix whose dimensions multiply past `i32::MAX` (`attempt to
/// multiply with overflow` in `parse_numeric_matrix_subelements`), and a data element whose
/// size is near `u32::MAX` (the same in `ceil_to_multiple`, `parse.rs:185`, rounding it up to 8).
/// `read_meta` now reports such a file as malformed.
#[test]
fn regression_mat_parser_overflows() {
    let Some(t) = graspnet_meta() else {
        return;
    };
    let cases = [
        // The dimensions of the first matrix (`cls_indexes`): 1 × 722,665,472.
        Edit::Overwrite {
            at: 160,
            with: vec![0, 0, 0, 3, 43],
        },
        // The size of the first data element: 0xFFFFFFFF.
        Edit::Overwrite {
            at: 132,
            with: vec![0xff; 4],
        },
    ];
    for edit in cases {
        let input = Input::Edits(vec![edit]);
        t.regression(1, &input);
        // And it is the parser's failure that is reported (the panic was caught).
        let path = t.dir().join("meta.mat");
        std::fs::write(&path, input.apply(&t.seed_bytes(1))).unwrap();
        let err = graspnet::read_meta(&path).unwrap_err().to_string();
        assert!(
            err.contains("meta.mat") && err.contains("parser failed"),
            "{err}"
        );
    }
}
