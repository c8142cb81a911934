//! Physics world: settling, snapshots, determinism across thread counts.

use std::sync::Arc;

use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, generate_scene};
use grasp_sim::terrain::{GroundSpec, TerrainSource};
use rayon::prelude::*;

fn tube() -> Arc<grasp_sim::objects::ObjectModel> {
    Arc::new(tube_model("tube_ref", &TubeDims::default()))
}

/// Height of object 0's centre above the ground under it, metres.
fn centre_above_ground_m(s: &grasp_sim::scene::SimScene) -> f64 {
    let (p, _) = s.world.object_pose(0);
    f64::from(p.z)
        - s.world
            .scene
            .terrain
            .height_at(f64::from(p.x), f64::from(p.y))
}

fn terrain(spec: &SceneSpec) -> TerrainSource {
    TerrainSource::load(&spec.ground, std::path::Path::new(".")).unwrap()
}

#[test]
fn the_reference_tube_settles_lying_on_the_plane() {
    let spec = SceneSpec {
        rocks: None,
        ..SceneSpec::default()
    };
    let t = terrain(&spec);
    let obj = tube();
    for index in 0..3 {
        let s = generate_scene(&spec, &t, &obj, 11, index).unwrap();
        let (p, q) = s.world.object_pose(0);
        // A closed cylinder at rest on a plane lies on its side: centre one radius up, axis level.
        assert!(
            (p.z - 0.01).abs() < 0.002,
            "scene {index}: centre z {}",
            p.z
        );
        let axis = q * grasp_sim::math::Vec3::Z;
        assert!(axis.z.abs() < 0.05, "scene {index}: axis {axis:?}");
        assert!(s.settle.steps < 2400);
        assert!(s.frame.mask_count(1) > 500, "the tube is in view");
        // Depth on the tube is the camera height less about a diameter.
        let d = s
            .frame
            .depth_m
            .iter()
            .zip(&s.frame.mask)
            .filter(|(_, m)| **m == 1)
            .map(|(d, _)| *d)
            .fold(f32::INFINITY, f32::min);
        assert!(
            (f64::from(d) - 0.38).abs() < 0.003,
            "nearest tube depth {d}"
        );
    }
}

#[test]
fn a_restored_snapshot_steps_exactly_like_the_original() {
    let spec = SceneSpec::default();
    let s = generate_scene(&spec, &terrain(&spec), &tube(), 5, 0).unwrap();
    let mut a = s.snapshot.restore();
    let mut b = s.snapshot.restore();
    // Push the tube in both, step both: identical to the bit.
    for w in [&mut a, &mut b] {
        let h = w.objects[0].body;
        w.physics.bodies[h].set_linvel(grasp_sim::math::Vec3::new(0.05, 0.0, 0.2), true);
        for _ in 0..200 {
            w.step();
        }
    }
    assert_eq!(a.object_pose(0), b.object_pose(0));
    let (p0, _) = s.world.object_pose(0);
    let (p1, _) = a.object_pose(0);
    assert!((p1 - p0).length() > 0.001, "the push moved it");
    // And a restored world matches the settled one.
    let c = s.snapshot.restore();
    assert_eq!(c.object_pose(0), s.world.object_pose(0));
}

fn scene_bytes(spec: &SceneSpec, t: &TerrainSource, threads: usize) -> Vec<Vec<u8>> {
    let obj = tube();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        (0..4u64)
            .into_par_iter()
            .map(|i| {
                let s = generate_scene(spec, t, &obj, 42, i).unwrap();
                let r = s.record("sim");
                let mut bytes = serde_json::to_vec(&r).unwrap();
                bytes.extend_from_slice(s.snapshot.physics_bytes());
                bytes
            })
            .collect()
    })
}

#[test]
fn same_seed_gives_identical_scenes_at_one_and_two_threads() {
    let spec = SceneSpec {
        ground: GroundSpec::Procedural {
            size_m: 0.8,
            cell_m: 0.02,
            amplitude_m: 0.02,
            octaves: 4,
            craters: 2,
            crater_radius_m: [0.05, 0.1],
        },
        ..SceneSpec::default()
    };
    let t = terrain(&spec);
    let one = scene_bytes(&spec, &t, 1);
    let two = scene_bytes(&spec, &t, 2);
    assert_eq!(one.len(), 4);
    for (i, (a, b)) in one.iter().zip(&two).enumerate() {
        assert!(a == b, "scene {i} differs between 1 and 2 threads");
    }
    assert!(one[0] != one[1], "different scenes differ");
}

fn sample_data() -> Option<std::path::PathBuf> {
    grasp_io::sample_data::root_with("terrain")
}

#[test]
fn the_mars_dem_becomes_a_scale_model_and_a_tube_settles_on_it() {
    let Some(data) = sample_data() else { return };
    let ground = GroundSpec::Dem {
        path: data.join("terrain/mars_hirise/examples/data/mars_dtm.npy"),
        metres_per_px: 1.01,
        cell_m: 0.01,
        vertical_scale: 0.25,
        rim_m: 0.15,
    };
    let t = TerrainSource::load(&ground, std::path::Path::new(".")).unwrap();
    let TerrainSource::Fixed(terrain) = &t else {
        panic!("a DEM is loaded once")
    };
    let g = terrain.grid.as_ref().unwrap();
    assert_eq!(
        (g.nx, g.ny),
        (70 + 30, 120 + 30),
        "70 columns (x) by 120 rows (y), and a rim of 15 cells on each side"
    );
    // The crop itself is where it was without the rim, and the rim mirrors it.
    let bare = GroundSpec::Dem {
        path: data.join("terrain/mars_hirise/examples/data/mars_dtm.npy"),
        metres_per_px: 1.01,
        cell_m: 0.01,
        vertical_scale: 0.25,
        rim_m: 0.0,
    };
    let TerrainSource::Fixed(bare) = TerrainSource::load(&bare, std::path::Path::new(".")).unwrap()
    else {
        panic!("a DEM is loaded once")
    };
    let b = bare.grid.as_ref().unwrap();
    assert_eq!((b.nx, b.ny), (70, 120));
    for (x, y) in [(0.0, 0.0), (0.2, -0.5), (-0.34, 0.59), (0.123, 0.321)] {
        assert!((terrain.height_at(x, y) - bare.height_at(x, y)).abs() < 1e-6);
    }
    // 0.05 m beyond the +x edge (x = 0.345 m) is the mirror of 0.05 m inside it.
    for y in [-0.4, 0.0, 0.3] {
        let out = terrain.height_at(0.345 + 0.05, y);
        let mirror = bare.height_at(0.345 - 0.05, y);
        assert!((out - mirror).abs() < 1e-6, "{out} vs {mirror}");
    }
    assert!(
        terrain.height_at(0.0, 0.0).abs() < 1e-6,
        "centred on the view"
    );
    let (lo, hi) = g.height_range();
    // 39 m of relief at 1:101, a quarter of it.
    let relief = f64::from(hi - lo);
    assert!((relief - 39.06 / 101.0 * 0.25).abs() < 0.01, "{relief}");
    let spec = SceneSpec {
        ground,
        ..SceneSpec::default()
    };
    let s = generate_scene(&spec, &t, &tube(), 1, 0).unwrap();
    // Resting on it, from both sides: the 2 cm tube's axis about its radius above the ground
    // (neither floating nor sunk in).
    let above = centre_above_ground_m(&s);
    assert!(
        (0.005..0.03).contains(&above),
        "resting on the terrain: axis {above} m above it"
    );
    assert_eq!(s.env.terrain, "dem:mars_dtm.npy");
}

#[test]
fn a_16_bit_png_heightmap_loads_with_its_height_scale() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("hm.png");
    write_grey16(&p, 5, 4, |c, r| (r * 1000 + c * 100) as u16);
    let ground = GroundSpec::Heightmap {
        path: p,
        cell_m: 0.1,
        height_scale_m: 65.535,
        rim_m: 0.0,
    };
    let TerrainSource::Fixed(t) = TerrainSource::load(&ground, std::path::Path::new(".")).unwrap()
    else {
        panic!()
    };
    let g = t.grid.as_ref().unwrap();
    assert_eq!((g.nx, g.ny), (5, 4));
    // Row 0 of the image is +y; height = value / 65535 · 65.535 m = value / 1000 m, re-centred.
    let top_left = g.height_at(-0.2, 0.15);
    let bottom_left = g.height_at(-0.2, -0.15);
    assert!(
        (bottom_left - top_left - 3.0).abs() < 1e-3,
        "{top_left} {bottom_left}"
    );
    let right = g.height_at(0.2, 0.15);
    assert!((right - top_left - 0.4).abs() < 1e-3);
}

#[test]
fn depth_noise_makes_stereo_holes_at_edges() {
    let spec = SceneSpec {
        depth_noise: Some(grasp_sim::scene::DepthNoiseSpec::default()),
        rocks: None,
        ..SceneSpec::default()
    };
    let s = generate_scene(&spec, &terrain(&spec), &tube(), 9, 0).unwrap();
    assert_eq!(s.depth_kind, "stereo");
    let holes = s.frame.depth_m.iter().filter(|d| **d == 0.0).count();
    let n = s.frame.depth_m.len();
    assert!(holes > n / 2000 && holes < n / 20, "{holes} holes of {n}");
    // On the flat ground the noise is about σ = 1 mm · 0.4² = 0.16 mm.
    let ground: Vec<f64> = s
        .frame
        .depth_m
        .iter()
        .zip(&s.frame.mask)
        .filter(|(d, m)| **m == 0 && **d > 0.0)
        .map(|(d, _)| f64::from(*d) - 0.4)
        .collect();
    let sd = (ground.iter().map(|e| e * e).sum::<f64>() / ground.len() as f64).sqrt();
    assert!((sd - 0.00016).abs() < 0.00003, "σ {sd}");
}

/// The reference tube on a plane under `gravity`, lying along y one radius up (it rolls along
/// x), after 24 steps to rest, then given `speed_mps` along x rolling without slipping:
/// the world and the tube's body.
fn rolling_tube(
    spec: &grasp_sim::world::PhysicsSpec,
    gravity: grasp_sim::math::Vec3,
    speed_mps: f32,
) -> (
    grasp_sim::world::SimWorld,
    rapier3d::prelude::RigidBodyHandle,
) {
    use grasp_sim::math::{Quat, Vec3};
    use grasp_sim::world::{SimWorld, StaticScene};
    let scene = StaticScene {
        terrain: grasp_sim::terrain::Terrain::plane(false),
        rocks: Vec::new(),
        regolith_offset_m: grasp_sim::math::Vec2::ZERO,
    };
    let mut w = SimWorld::new(spec, scene);
    w.physics.gravity = gravity;
    let i = w.add_object(
        tube(),
        Vec3::new(0.0, 0.0, 0.01),
        Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
        1,
    );
    for _ in 0..24 {
        w.step();
    }
    let body = w.objects[i].body;
    let rb = w.physics.bodies.get_mut(body).unwrap();
    rb.set_linvel(Vec3::new(speed_mps, 0.0, 0.0), true);
    rb.set_angvel(Vec3::new(0.0, speed_mps / 0.01, 0.0), true);
    (w, body)
}

/// Spins the reference tube up to `speed_mps` rolling on the Mars plane and returns its
/// angular speed after `steps` steps.
fn roll(rolling_friction: f64, speed_mps: f32, steps: u32) -> f32 {
    let mut spec = grasp_sim::world::PhysicsSpec::default();
    spec.object.rolling_friction = rolling_friction;
    let g = grasp_sim::math::Vec3::new(0.0, 0.0, -3.71);
    let (mut w, body) = rolling_tube(&spec, g, speed_mps);
    for _ in 0..steps {
        w.step();
    }
    w.physics.bodies[body].angvel().length()
}

#[test]
fn rolling_friction_stops_a_rolling_tube_as_bullet_does() {
    // Bullet's rolling friction (the reference tube's 0.0005 × the plane's friction 0.8) is
    // a torque of up to r·μ·N against rolling: the 50 g tube of radius 1 cm, rolling at
    // 2 cm/s (2 rad/s), decelerates at about r·μ·g·m / I_contact and stops within a second.
    // 10 cm/s (10 rad/s) at r·μ·g / (I/m) ≈ 0.0004 · 3.71 / 2e-4 ≈ 7 rad/s² stops in about
    // 1.4 s; the facets of the 32-sided hull take a little more.
    let with = roll(0.0005, 0.1, 480);
    assert!(with < 0.05, "still rolling at {with} rad/s after 2 s");
    let early = roll(0.0005, 0.1, 60);
    assert!(early > 3.0, "stopped too soon: {early} rad/s after 0.25 s");
    // Without it the tube rolls on (the damping and the facets slow it a little).
    let without = roll(0.0, 0.1, 240);
    assert!(without > 1.0, "{without} rad/s after 1 s");
}

/// A 41 × 41 PNG ramp falling 15° towards +x (a 0.4 m patch at 1 cm cells).
fn ramp_png(dir: &std::path::Path) -> (std::path::PathBuf, f64) {
    let p = dir.join("ramp.png");
    let n = 41u32;
    let drop_m = 0.4 * 15f64.to_radians().tan();
    write_grey16(&p, n, n, |c, _r| {
        ((n - 1 - c) as f64 / f64::from(n - 1) * 65535.0).round() as u16
    });
    (p, drop_m)
}

/// Writes a `w × h` 16-bit grey PNG whose pixel (column, row) is `value(c, r)`.
fn write_grey16(path: &std::path::Path, w: u32, h: u32, value: impl Fn(u32, u32) -> u16) {
    let mut data = Vec::new();
    for r in 0..h {
        for c in 0..w {
            data.extend_from_slice(&value(c, r).to_be_bytes());
        }
    }
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    enc.write_header().unwrap().write_image_data(&data).unwrap();
}

/// Regression (scenes lost on the DEM: tubes rolled off the patch or out of the view). On a
/// 15° ramp a dropped tube rolls down to the +x edge. Without a rim it falls off the patch
/// or leaves a centred view; with the mirrored rim it stops in the valley at the edge, and a
/// camera aimed at it (offset, kept over the ground) sees all of it.
#[test]
fn a_tube_rolling_off_the_patch_stops_in_the_rim_and_stays_in_view() {
    let dir = tempfile::tempdir().unwrap();
    let (path, drop_m) = ramp_png(dir.path());
    let spec = |rim_m: f64, aim: grasp_sim::scene::Aim, aim_offset_m: f64| SceneSpec {
        ground: GroundSpec::Heightmap {
            path: path.clone(),
            cell_m: 0.01,
            height_scale_m: drop_m,
            rim_m,
        },
        rocks: None,
        max_attempts: 1,
        camera: grasp_sim::scene::CameraSpec {
            aim,
            aim_offset_m,
            ..Default::default()
        },
        ..SceneSpec::default()
    };
    let bare = spec(0.0, grasp_sim::scene::Aim::Centre, 0.0);
    let rimmed = spec(0.3, grasp_sim::scene::Aim::Object, 0.08);
    rimmed.validate().unwrap();
    let (tb, tr) = (terrain(&bare), terrain(&rimmed));
    let obj = tube();
    let mut lost_bare = 0;
    for index in 0..6 {
        if generate_scene(&bare, &tb, &obj, 5, index).is_err() {
            lost_bare += 1;
        }
        let s = generate_scene(&rimmed, &tr, &obj, 5, index)
            .unwrap_or_else(|e| panic!("scene {index} with the rim: {e}"));
        let above = centre_above_ground_m(&s);
        assert!(
            (0.003..0.03).contains(&above),
            "scene {index}: resting on the ground, centre {above} m above it"
        );
        assert!(s.frame.mask_count(1) > 300, "scene {index}: in view");
    }
    assert!(
        lost_bare >= 3,
        "the ramp should lose most scenes without a rim, lost {lost_bare} of 6"
    );
}

/// Rolls the reference tube across a `slope_deg` slope (gravity tilted towards +x) from
/// 0.1 m/s, as `tests/physics/pybullet_rolling.py` does: (distance rolled, m; time to stop, s).
fn roll_to_stop(tube_rolling_m: f64, ground_rolling_m: f64, slope_deg: f64) -> (f64, Option<f64>) {
    let mut spec = grasp_sim::world::PhysicsSpec::default();
    spec.object.rolling_friction = tube_rolling_m;
    spec.ground.rolling_friction = ground_rolling_m;
    let a = slope_deg.to_radians();
    let g = grasp_sim::math::Vec3::new((3.71 * a.sin()) as f32, 0.0, -(3.71 * a.cos()) as f32);
    let (mut w, body) = rolling_tube(&spec, g, 0.1);
    let x0 = w.physics.bodies[body].translation().x;
    let mut calm = 0;
    let mut stopped = None;
    for n in 1..=2400u32 {
        w.step();
        let rb = &w.physics.bodies[body];
        calm = if rb.angvel().length() < 0.05 || rb.is_sleeping() {
            calm + 1
        } else {
            0
        };
        if calm >= 24 {
            stopped = Some(f64::from(n - 24) / 240.0);
            break;
        }
    }
    let x = w.physics.bodies[body].translation().x;
    (f64::from(x - x0), stopped)
}

/// Bullet's rolling friction acts for every pair, the ground's included (r₁·μ₂ + r₂·μ₁),
/// checked on the stopping distance of a tube rolling from 0.1 m/s against PyBullet 3.2.7 on the
/// same cases (`tests/physics/pybullet_rolling.py`, run 2026-12-23; its figures are pasted
/// here) and against the ideal cylinder, d = v² · 1.5 R / (2 g (r cos α − R sin α)).
///
/// Rolling friction itself matches the ideal: the deceleration it adds (1/d less 1/d₀, d₀ the
/// distance with none) is within 10 % of the ideal's in every case, where PyBullet's solver
/// applies 0.66–0.83 of it. The distances themselves are shorter than PyBullet's (0.4–0.8 of
/// them) for another reason, which the first case shows: with no rolling friction at all our
/// 32-sided hull stops after about 8 cm (each edge it rolls over is an inelastic impact), while
/// PyBullet's hull, rounded by its collision margin, rolls on for metres (1.35 m in 10 s).
#[test]
fn rolling_friction_of_every_pair_stops_a_tube_where_pybullet_does() {
    let (r, g) = (0.01, 3.71);
    let (d0, _) = roll_to_stop(0.0, 0.0, 0.0);
    assert!((0.04..0.15).contains(&d0), "facet losses alone: {d0} m");
    // (tube r, ground r, slope °) → PyBullet's (distance m, stop s).
    let pybullet = [
        ((0.0005, 0.0, 0.0), (0.0729, 1.408)),
        ((0.0, 0.002, 0.0), (0.0151, 0.296)),
        ((0.0005, 0.002, 0.0), (0.0120, 0.233)),
        ((0.0, 0.002, 4.0), (0.0290, 0.617)),
        ((0.0005, 0.002, 6.0), (0.0314, 0.567)),
    ];
    for ((rt, rg, slope), (d_pb, t_pb)) in pybullet {
        let (d, t) = roll_to_stop(rt, rg, slope);
        let a = f64::to_radians(slope);
        let combined = rt * 0.8 + rg * 0.8;
        let ideal = 0.1f64.powi(2) * 1.5 * r / (2.0 * g * (combined * a.cos() - r * a.sin()));
        let added = 1.0 / d - 1.0 / d0;
        eprintln!(
            "tube {rt} ground {rg} slope {slope}°: ours {d:.4} m in {t:?} s, PyBullet {d_pb} m in {t_pb} s, ideal cylinder {ideal:.4} m; added 1/d {added:.1} vs ideal {:.1}",
            1.0 / ideal
        );
        let t = t.unwrap_or_else(|| panic!("case {rt} {rg} {slope}: still rolling after 10 s"));
        assert!(
            (added * ideal - 1.0).abs() < 0.10,
            "case {rt} {rg} {slope}: rolling friction adds {added:.1} 1/m, the ideal {:.1}",
            1.0 / ideal
        );
        assert!(
            (0.4..1.0).contains(&(d / d_pb)),
            "case {rt} {rg} {slope}: {d} m against PyBullet's {d_pb} m"
        );
        assert!((0.4..1.0).contains(&(t / t_pb)), "{t} s against {t_pb} s");
    }
}
