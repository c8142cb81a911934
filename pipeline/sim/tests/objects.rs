//! Mesh conversion on the real YCB samples, URDF round trips, and bad meshes named.

use std::path::{Path, PathBuf};

use grasp_sim::Intrinsics;
use grasp_sim::mesh::{self, MeshError, TubeCaps};
use grasp_sim::objects::{
    MeshConvert, MeshScale, ObjectKind, VhacdSpec, ViewFit, convert_mesh, read_urdf, write_urdf,
};

fn sample_data() -> Option<PathBuf> {
    grasp_io::sample_data::root_with("ycb")
}

fn convert_opts(scale: MeshScale) -> MeshConvert {
    MeshConvert {
        scale,
        view: ViewFit {
            intrinsics: Intrinsics::d435_color(),
            height_m: 0.4,
        },
        mass_kg: None,
        density_kg_m3: 800.0,
        vhacd: VhacdSpec::default(),
    }
}

#[test]
fn the_ycb_banana_converts_with_texture_parts_mass_and_urdf() {
    let Some(data) = sample_data() else { return };
    let path = data
        .join("ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj");
    let c = convert_mesh("banana", &path, &convert_opts(MeshScale::Factor(1.0))).unwrap();
    let m = &c.model;
    assert_eq!(m.kind, ObjectKind::Mesh);
    assert!(m.texture.is_some(), "the banana has a texture");
    assert!(!m.visual.uvs.is_empty());
    assert!(
        !m.parts.is_empty() && m.parts.len() <= 16,
        "{} parts",
        m.parts.len()
    );
    // A banana is about 0.2 m long in metres.
    let size = m.bbox_max_m - m.bbox_min_m;
    assert!(
        size.max_element() > 0.15 && size.max_element() < 0.25,
        "{size:?}"
    );
    assert!(
        m.mass.mass_kg > 0.02 && m.mass.mass_kg < 0.3,
        "{} kg",
        m.mass.mass_kg
    );
    let i = m.mass.inertia_kgm2;
    assert!(i[0] > 0.0 && i[4] > 0.0 && i[8] > 0.0);

    let dir = tempfile::tempdir().unwrap();
    let files = write_urdf(m, dir.path()).unwrap();
    assert_eq!(files.collision.len(), m.parts.len());
    assert!(dir.path().join("texture.png").is_file());
    let back = read_urdf(
        "banana",
        ObjectKind::Mesh,
        &m.source_path,
        m.scale,
        &files.urdf,
    )
    .unwrap();
    assert!((back.mass.mass_kg - m.mass.mass_kg).abs() < 1e-9);
    assert_eq!(back.parts.len(), m.parts.len());
    assert!(
        back.texture.is_some(),
        "the texture comes back through visual.mtl"
    );

    // Fit to the view: the largest side becomes half the footprint's short side.
    let c = convert_mesh("banana", &path, &convert_opts(MeshScale::FitView(0.5))).unwrap();
    let size = c.model.bbox_max_m - c.model.bbox_min_m;
    let want = 0.5 * 0.4 * 480.0 / 615.0;
    assert!(
        (f64::from(size.max_element()) - want).abs() < 1e-4,
        "{size:?} vs {want}"
    );
}

#[test]
fn a_ycb_mesh_without_its_texture_converts_with_a_note() {
    let Some(data) = sample_data() else { return };
    let path = data.join(
        "ycb/pybullet_object_models/ycb_objects/YcbMustardBottle/textured_simple_reoriented.obj",
    );
    let c = convert_mesh("mustard", &path, &convert_opts(MeshScale::SizeM(0.12))).unwrap();
    assert!(c.model.texture.is_none());
    assert!(
        c.notes.iter().any(|n| n.contains("texture_map.png")),
        "{:?}",
        c.notes
    );
    let size = c.model.bbox_max_m - c.model.bbox_min_m;
    assert!((size.max_element() - 0.12).abs() < 1e-5);
}

#[test]
fn stl_meshes_convert() {
    let dir = tempfile::tempdir().unwrap();
    let m = mesh::tube_mesh(0.1, 0.02, None, TubeCaps::Both, 24);
    let tris: Vec<stl_io::Triangle> = m
        .triangles
        .iter()
        .map(|t| {
            let v = t.map(|i| {
                let p = m.positions[i as usize];
                stl_io::Vector::new([p.x, p.y, p.z])
            });
            stl_io::Triangle {
                normal: stl_io::Vector::new([0.0, 0.0, 0.0]),
                vertices: v,
            }
        })
        .collect();
    let path = dir.path().join("tube.stl");
    stl_io::write_stl(&mut std::fs::File::create(&path).unwrap(), tris.iter()).unwrap();
    let c = convert_mesh("stl_tube", &path, &convert_opts(MeshScale::Factor(1.0))).unwrap();
    // Volume π r² L (24-gon) × 800 kg/m³.
    let area = 12.0 * 0.02f64 * 0.02 * (std::f64::consts::TAU / 24.0).sin();
    let want = area * 0.1 * 800.0;
    assert!(
        (c.model.mass.mass_kg - want).abs() / want < 1e-4,
        "{} vs {want}",
        c.model.mass.mass_kg
    );
    assert!(c.notes.is_empty(), "{:?}", c.notes);
}

#[test]
fn bad_meshes_are_reported_with_their_file() {
    let dir = tempfile::tempdir().unwrap();
    let nan = dir.path().join("nan.obj");
    std::fs::write(
        &nan,
        "v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    )
    .unwrap();
    let empty = dir.path().join("empty.obj");
    std::fs::write(&empty, "# nothing\n").unwrap();
    let missing = dir.path().join("missing.stl");
    for (p, want) in [
        (&nan, "not finite"),
        (&empty, "no triangles"),
        (&missing, "cannot read"),
    ] {
        let e = convert_mesh("x", p, &convert_opts(MeshScale::Factor(1.0))).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(&p.display().to_string()) && msg.contains(want),
            "{msg}"
        );
    }
    assert!(matches!(
        mesh::load_mesh(Path::new("a.gltf")),
        Err(MeshError::Format { .. })
    ));
}
