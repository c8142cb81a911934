//! Writes a few scenes as PNGs (RGB, colour-mapped depth, mask) to `/tmp/sim_gallery/`:
//! tubes and YCB objects on regolith, procedural and DEM terrain, under a low sun.
//!
//! `cargo run --release -p grasp-sim --example render_gallery` (reads the YCB meshes and the
//! Mars DEM from `$GRASP_SAMPLE_DATA`, default `../shared/data` beside the repository).

use std::path::PathBuf;
use std::sync::Arc;

use grasp_sim::Intrinsics;
use grasp_sim::encode::{depth_colormap, png_gray, png_rgb};
use grasp_sim::mesh::TubeCaps;
use grasp_sim::objects::{
    MeshConvert, MeshScale, TubeDims, VhacdSpec, ViewFit, convert_mesh, tube_model,
};
use grasp_sim::scene::{Aim, SceneSpec, generate_scene};
use grasp_sim::terrain::{GroundSpec, TerrainSource};

fn main() {
    let data = grasp_io::sample_data::dir();
    let out = PathBuf::from("/tmp/sim_gallery");
    std::fs::create_dir_all(&out).unwrap();
    let ycb = data.join("ycb/pybullet_object_models/ycb_objects");
    let convert = |name: &str, scale: MeshScale| {
        let path = ycb.join(name).join("textured_simple_reoriented.obj");
        let opts = MeshConvert {
            scale,
            view: ViewFit {
                intrinsics: Intrinsics::d435_color(),
                height_m: 0.4,
            },
            mass_kg: None,
            density_kg_m3: 600.0,
            vhacd: VhacdSpec::default(),
        };
        match convert_mesh(name, &path, &opts) {
            Ok(c) => Some(Arc::new(c.model)),
            Err(e) => {
                eprintln!("skipping {name}: {e}");
                None
            }
        }
    };
    let low_sun = |spec: &mut SceneSpec, el: f64| {
        spec.lighting.sun_elevation_deg = [el, el];
    };
    let mut jobs: Vec<(&str, SceneSpec, Arc<grasp_sim::objects::ObjectModel>)> = Vec::new();
    let tube = Arc::new(tube_model("tube_ref", &TubeDims::default()));
    let mut s = SceneSpec::default();
    low_sun(&mut s, 14.0);
    jobs.push(("tube_regolith_rocks", s, tube.clone()));

    let hollow = Arc::new(tube_model(
        "tube_hollow",
        &TubeDims {
            wall_m: Some(0.0015),
            caps: TubeCaps::One,
            diameter_m: 0.026,
            length_m: 0.1,
            mass_kg: None,
            ..TubeDims::default()
        },
    ));
    let mut s = SceneSpec {
        ground: GroundSpec::Procedural {
            size_m: 1.0,
            cell_m: 0.008,
            amplitude_m: 0.025,
            octaves: 5,
            craters: 5,
            crater_radius_m: [0.04, 0.14],
        },
        ..SceneSpec::default()
    };
    s.camera.tilt_deg = [25.0, 25.0];
    s.camera.aim = Aim::Object;
    low_sun(&mut s, 18.0);
    jobs.push(("hollow_tube_procedural_tilted", s, hollow));

    if let Some(banana) = convert("YcbBanana", MeshScale::Factor(1.0)) {
        let mut s = SceneSpec::default();
        low_sun(&mut s, 12.0);
        jobs.push(("banana_regolith", s, banana.clone()));
        let dem = data.join("terrain/mars_hirise/examples/data/mars_dtm.npy");
        if dem.is_file() {
            let mut s = SceneSpec {
                ground: GroundSpec::Dem {
                    path: dem,
                    metres_per_px: 1.01,
                    cell_m: 0.01,
                    vertical_scale: 0.25,
                    rim_m: 0.15,
                },
                ..SceneSpec::default()
            };
            s.camera.tilt_deg = [30.0, 30.0];
            s.camera.aim = Aim::Object;
            s.lighting.haze_per_m = 0.4;
            low_sun(&mut s, 20.0);
            jobs.push(("banana_mars_dem_haze", s, banana));
        }
    }
    if let Some(m) = convert("YcbMustardBottle", MeshScale::FitView(0.45)) {
        let mut s = SceneSpec::default();
        low_sun(&mut s, 16.0);
        jobs.push(("mustard_fit_view", s, m));
    }
    for (name, spec, object) in jobs {
        let terrain = TerrainSource::load(&spec.ground, std::path::Path::new(".")).unwrap();
        match generate_scene(&spec, &terrain, &object, 2026, 0) {
            Ok(scene) => {
                let f = &scene.frame;
                std::fs::write(
                    out.join(format!("{name}_rgb.png")),
                    png_rgb(f.width, f.height, &f.rgb),
                )
                .unwrap();
                std::fs::write(
                    out.join(format!("{name}_depth.png")),
                    png_rgb(f.width, f.height, &depth_colormap(&f.depth_m)),
                )
                .unwrap();
                let mask: Vec<u8> = f.mask.iter().map(|m| m.saturating_mul(255)).collect();
                std::fs::write(
                    out.join(format!("{name}_mask.png")),
                    png_gray(f.width, f.height, &mask),
                )
                .unwrap();
                println!(
                    "{name}: settled in {} steps, {} object pixels, sun {:.0}°",
                    scene.settle.steps,
                    f.mask_count(1),
                    scene.env.sun_elevation_rad.to_degrees()
                );
            }
            Err(e) => println!("{name}: {e}"),
        }
    }
    println!("wrote {}", out.display());
}
