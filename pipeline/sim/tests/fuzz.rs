//! Bad input never panics (issue 15, part 7): the simulation's readers of outside files (OBJ
//! and its MTL, STL, texture PNGs, object URDFs, the DEM `.npy` and heightmap PNGs), given
//! truncated, mutated or random bytes (see `io/tests/support/fuzz.rs`), return a value or an
//! error naming the file, never panic. Seeds: the YCB banana's collision mesh and its MTL and
//! URDF, the reference's `tube_32.obj` (`shared/anchors`), the Robotiq STL meshes, the Mars DEM,
//! small PNGs from the datasets, and an ASCII STL and PNG heightmaps written here.

#[path = "../../io/tests/support/fuzz.rs"]
mod fuzz_support;

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use fuzz_support::{Input, Target};
use grasp_sim::mesh::{load_mesh, load_texture, validate};
use grasp_sim::objects::{ObjectKind, read_urdf};
use grasp_sim::terrain::{GroundSpec, TerrainSource};

fn sample(rel: &str) -> Option<Vec<u8>> {
    grasp_io::sample_data::find(rel).map(|p| fs::read(p).unwrap())
}

const BANANA: &str = "ycb/pybullet_object_models/ycb_objects/YcbBanana";

/// What `convert_mesh` and `read_urdf` do with a mesh file before the physics: read it, then
/// validate it.
fn read_mesh(file: &Path) -> Result<(), String> {
    let loaded = load_mesh(file).map_err(|e| e.to_string())?;
    validate(&loaded.mesh, file).map_err(|e| e.to_string())?;
    Ok(())
}

/// A tetrahedron as ASCII STL.
fn ascii_stl() -> Vec<u8> {
    let v = [
        [0.0, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, 0.0, 0.1],
    ];
    let mut s = String::from("solid tetra\n");
    for t in [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]] {
        s.push_str("  facet normal 0 0 0\n    outer loop\n");
        for i in t {
            let [x, y, z] = v[i];
            writeln!(s, "      vertex {x} {y} {z}").unwrap();
        }
        s.push_str("    endloop\n  endfacet\n");
    }
    s.push_str("endsolid tetra\n");
    s.into_bytes()
}

/// OBJ meshes (with the banana's MTL beside them) and its MTL.
fn obj() -> Option<Target> {
    let mtl = sample(&format!("{BANANA}/collision_vhacd.mtl"))?;
    Some(
        // A fuzzed MTL is read through the banana's OBJ, which names it.
        Target::new("obj mesh", |dir, file| {
            if file.extension().is_some_and(|e| e == "mtl") {
                read_mesh(&dir.join("banana.obj"))
            } else {
                read_mesh(file)
            }
        })
        .seed(
            "banana.obj",
            sample(&format!("{BANANA}/collision_vhacd.obj"))?,
        )
        .seed("tube.obj", sample("../anchors/tube_32.obj")?)
        .seed("collision_vhacd.mtl", mtl)
        .also(&["banana.obj"]),
    )
}

/// Binary STL meshes (the Robotiq's) and an ASCII one.
fn stl() -> Option<Target> {
    Some(
        Target::new("stl mesh", |_, file| read_mesh(file))
            .seed(
                "mesh.stl",
                sample(
                    "gripper/pick-place-robot/meshes/robotiq_2f_85/collision/inner_finger_coarse.STL",
                )?,
            )
            .seed(
                "mesh.stl",
                sample(
                    "gripper/robotiq_2f_85_gripper_visualization/meshes/collision/robotiq_arg2f_base_link.stl",
                )?,
            )
            .seed("mesh.stl", ascii_stl()),
    )
}

/// Texture PNGs: small grey and 1-bit ones from the datasets (the YCB texture is 2.9 MB).
fn texture() -> Option<Target> {
    let jacquard = "jacquard/Jacquard_Samples/Samples/1d7830c5d0322518d95aa859a460a9ec";
    Some(
        Target::new("texture png", |_, file| {
            load_texture(file).map(drop).map_err(|e| e.to_string())
        })
        .seed(
            "texture.png",
            sample(&format!(
                "{jacquard}/0_1d7830c5d0322518d95aa859a460a9ec_mask.png"
            ))?,
        )
        .seed(
            "texture.png",
            sample("graspnet/doc/example_data/workspace_mask.png")?,
        ),
    )
}

/// The banana's `model.urdf` with its collision mesh, the visual mesh stood in by the small
/// `tube_32.obj` (the real one is 1.4 MB). An error may name the URDF or a mesh it refers to
/// (both are in the item's folder).
fn urdf() -> Option<Target> {
    let t = Target::new("object urdf", |_, file| {
        read_urdf("banana", ObjectKind::Mesh, "banana", 1.0, file)
            .map(drop)
            .map_err(|e| e.to_string())
    })
    .file(
        "collision_vhacd.obj",
        &sample(&format!("{BANANA}/collision_vhacd.obj"))?,
    )
    .file(
        "collision_vhacd.mtl",
        &sample(&format!("{BANANA}/collision_vhacd.mtl"))?,
    )
    .file(
        "textured_simple_reoriented.obj",
        &sample("../anchors/tube_32.obj")?,
    )
    .seed("model.urdf", sample(&format!("{BANANA}/model.urdf"))?);
    let dir = t.dir().display().to_string();
    Some(t.also(&[&dir]))
}

fn dem_spec(file: &Path) -> GroundSpec {
    GroundSpec::Dem {
        path: file.to_owned(),
        metres_per_px: 1.01,
        cell_m: 0.01,
        vertical_scale: 1.0,
        rim_m: 0.15,
    }
}

/// The Mars DEM (`.npy`, float32 120×70) and a float32 grid written here.
fn dem() -> Option<Target> {
    let small = ndarray::Array2::<f32>::from_shape_fn((5, 4), |(r, c)| (r * 4 + c) as f32);
    let mut written = Vec::new();
    ndarray_npy::WriteNpyExt::write_npy(&small, &mut written).unwrap();
    Some(
        Target::new("dem npy", |dir, file| {
            TerrainSource::load(&dem_spec(file), dir)
                .map(drop)
                .map_err(|e| e.to_string())
        })
        .seed(
            "dem.npy",
            sample("terrain/mars_hirise/examples/data/mars_dtm.npy")?,
        )
        .seed("dem.npy", written),
    )
}

fn heightmap_png(bit_depth: png::BitDepth) -> Vec<u8> {
    let (w, h) = (24u32, 20u32);
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(bit_depth);
    let mut writer = enc.write_header().unwrap();
    let data: Vec<u8> = match bit_depth {
        png::BitDepth::Sixteen => (0..w * h)
            .flat_map(|i| ((i * 97) as u16).to_be_bytes())
            .collect(),
        _ => (0..w * h).map(|i| (i * 7) as u8).collect(),
    };
    writer.write_image_data(&data).unwrap();
    writer.finish().unwrap();
    out
}

/// Heightmap PNGs (16- and 8-bit grey, written here).
fn heightmap() -> Target {
    Target::new("heightmap png", |dir, file| {
        let spec = GroundSpec::Heightmap {
            path: file.to_owned(),
            cell_m: 0.01,
            height_scale_m: 0.05,
            rim_m: 0.15,
        };
        TerrainSource::load(&spec, dir)
            .map(drop)
            .map_err(|e| e.to_string())
    })
    .seed("h.png", heightmap_png(png::BitDepth::Sixteen))
    .seed("h.png", heightmap_png(png::BitDepth::Eight))
}

#[test]
fn fuzz_obj() {
    if let Some(t) = obj() {
        t.fuzz(256);
    }
}

#[test]
fn fuzz_stl() {
    if let Some(t) = stl() {
        t.fuzz(256);
    }
}

#[test]
fn fuzz_texture() {
    if let Some(t) = texture() {
        t.fuzz(128);
    }
}

#[test]
fn fuzz_urdf() {
    if let Some(t) = urdf() {
        t.fuzz(256);
    }
}

#[test]
fn fuzz_dem() {
    if let Some(t) = dem() {
        t.fuzz(256);
    }
}

#[test]
fn fuzz_heightmap() {
    heightmap().fuzz(256);
}

/// Every seed reads as it is.
#[test]
fn seeds_read() {
    heightmap().seeds_read();
    for t in [obj(), stl(), texture(), urdf(), dem()]
        .into_iter()
        .flatten()
    {
        t.seeds_read();
    }
}

/// Found: an MTL colour line with fewer than three values (`Ka` alone: the banana's MTL cut at
/// 80 bytes) made tobj 4.0.5 panic (`parse_float3` unwraps, tobj `lib.rs:783`). `load_mesh`
/// now checks MTL files before tobj parses them (a bad MTL leaves the mesh untextured).
#[test]
fn regression_mtl_colour_line_cut_short() {
    if let Some(t) = obj() {
        t.regression(2, &Input::Truncate(80));
        for line in ["Kd 0.5 0.5", "Ks", "Ke 1", "Ka 1 1\n"] {
            let mut mtl = b"newmtl a\n".to_vec();
            mtl.extend_from_slice(line.as_bytes());
            t.regression(2, &Input::Random(mtl));
        }
    }
}

/// Found (in the GraspNet reader, the same in the DEM's): a `.npy` header declaring a 10⁶ × 10⁶
/// float32 grid (4 TB) in a file of 64 bytes made ndarray-npy's up-front allocation fail and
/// abort the process. The DEM reader now checks the declared size against the file first.
#[test]
fn regression_dem_header_declaring_terabytes() {
    let mut header =
        "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000, 1000000), }".to_owned();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(&[0; 64]);
    if let Some(t) = dem() {
        t.regression(0, &Input::Random(bytes));
    }
}
