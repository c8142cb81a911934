//! The rasterizer against analytic cases: plane depth, sphere silhouette and depth, cube area,
//! perspective-correct texturing, shadows.

use std::sync::Arc;

use grasp_sim::math::{DVec3, Pose32, Quat, Vec2, Vec3};
use grasp_sim::raster::{self, Albedo, Frame, Instance, Lighting, Mesh, Renderer, Texture};
use grasp_sim::{Camera, Intrinsics};

fn instance(mesh: Mesh, pose: Pose32, mask_id: u8) -> Instance {
    Instance {
        mesh: Arc::new(mesh),
        world_from_local: pose,
        albedo: Albedo::Constant(Vec3::splat(0.5)),
        mask_id,
        casts_shadow: true,
    }
}

fn render(camera: &Camera, scene: &[Instance], light: &Lighting) -> Frame {
    let mut frame = Frame::default();
    Renderer::new().render(camera, scene, light, &mut frame);
    frame
}

fn no_shadow() -> Lighting {
    Lighting {
        shadow_map_px: 0,
        ..Lighting::default()
    }
}

#[test]
fn plane_at_known_distance_gives_exact_depth() {
    let ground = instance(raster::ground_quad(5.0), Pose32::IDENTITY, 0);
    // Straight down: every pixel sees the plane at exactly the camera height.
    let cam = Camera::looking_down(Intrinsics::d435_color(), DVec3::ZERO, 0.4, 0.0, 0.0);
    let f = render(&cam, std::slice::from_ref(&ground), &no_shadow());
    let worst = f
        .depth_m
        .iter()
        .map(|d| (f64::from(*d) - 0.4).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "worst depth error {worst} m");
    assert!(f.mask.iter().all(|&m| m == 0));

    // Tilted 35°: the depth of each pixel is the camera z of its ray's hit on z = 0.
    let cam = Camera::looking_down(
        Intrinsics::reference(),
        DVec3::ZERO,
        0.5,
        35f64.to_radians(),
        0.3,
    );
    let f = render(&cam, std::slice::from_ref(&ground), &no_shadow());
    let mut worst = 0.0f64;
    for v in 0..480u32 {
        for u in 0..640u32 {
            let hit = cam.pixel_on_plane(f64::from(u), f64::from(v), 0.0).unwrap();
            let z = cam.world_to_camera(hit).z;
            let d = f64::from(f.depth_m[(v * 640 + u) as usize]);
            worst = worst.max((d - z).abs() / z);
        }
    }
    assert!(worst < 2e-6, "worst relative depth error {worst}");
}

/// Ray-sphere intersection depth (camera z) of pixel (u, v), if the ray hits.
fn sphere_depth(cam: &Camera, centre: DVec3, r: f64, u: f64, v: f64) -> Option<f64> {
    let ray = cam.pixel_ray(u, v); // camera-z component 1
    let o = cam.position_m;
    let a = ray.length_squared();
    let oc = o - centre;
    let b = 2.0 * ray.dot(oc);
    let c = oc.length_squared() - r * r;
    let disc = b * b - 4.0 * a * c;
    (disc >= 0.0).then(|| (-b - disc.sqrt()) / (2.0 * a))
}

#[test]
fn sphere_silhouette_and_depth_match_the_projection() {
    let r = 0.05;
    let cam = Camera::looking_down(Intrinsics::d435_color(), DVec3::ZERO, 0.4, 0.2, 0.0);
    for centre in [DVec3::new(0.0, 0.0, 0.0), DVec3::new(0.07, -0.04, 0.02)] {
        let sphere = instance(
            raster::uv_sphere(r as f32, 512),
            Pose32::new(Quat::IDENTITY, centre.as_vec3()),
            7,
        );
        let f = render(&cam, &[sphere], &no_shadow());
        let px_m = 0.4 / 615.0; // one pixel at the sphere's distance, metres
        let (mut inside_missed, mut outside_hit, mut analytic_area) = (0, 0, 0usize);
        let mut worst_depth = 0.0f64;
        for v in 0..480u32 {
            for u in 0..640u32 {
                let i = (v * 640 + u) as usize;
                let ray = cam.pixel_ray(f64::from(u), f64::from(v)).normalize();
                let oc = centre - cam.position_m;
                // Distance from the sphere centre to the pixel's ray.
                let dist = (oc - ray * oc.dot(ray)).length();
                let masked = f.mask[i] == 7;
                analytic_area += usize::from(dist < r);
                if dist < r - px_m && !masked {
                    inside_missed += 1;
                }
                if dist > r + px_m && masked {
                    outside_hit += 1;
                }
                if dist < 0.9 * r && masked {
                    let z = sphere_depth(&cam, centre, r, f64::from(u), f64::from(v)).unwrap();
                    worst_depth = worst_depth.max((f64::from(f.depth_m[i]) - z).abs());
                }
            }
        }
        assert_eq!(
            inside_missed, 0,
            "pixels well inside the silhouette not drawn"
        );
        assert_eq!(outside_hit, 0, "pixels well outside the silhouette drawn");
        let area = f.mask_count(7);
        let rel = (area as f64 - analytic_area as f64).abs() / analytic_area as f64;
        assert!(rel < 0.01, "area {area} vs analytic {analytic_area}");
        assert!(worst_depth < 2e-5, "worst depth error {worst_depth} m");
    }
}

/// Area of the convex hull of 2-D points (monotone chain).
fn hull_area(mut pts: Vec<(f64, f64)>) -> f64 {
    pts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    let n = hull.len();
    (0..n)
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum::<f64>()
        .abs()
        / 2.0
}

#[test]
fn unit_cube_mask_area_matches_the_projected_area_within_a_row() {
    // A unit cube 3 m in front of a camera, turned about two axes.
    let cam = Camera::looking_down(Intrinsics::reference(), DVec3::ZERO, 3.0, 0.0, 0.0);
    for (k, rot) in [
        Quat::IDENTITY,
        Quat::from_euler(grasp_sim::math::glam::EulerRot::XYZ, 0.4, 0.7, 0.2),
        Quat::from_euler(grasp_sim::math::glam::EulerRot::XYZ, -1.1, 0.3, 2.0),
    ]
    .into_iter()
    .enumerate()
    {
        let pose = Pose32::new(rot, Vec3::new(0.1, -0.05, 0.0));
        let cube = instance(raster::cuboid(Vec3::splat(0.5)), pose, 3);
        let f = render(&cam, std::slice::from_ref(&cube), &no_shadow());
        let pts: Vec<(f64, f64)> = cube
            .mesh
            .positions
            .iter()
            .map(|p| {
                let (u, v, _) = cam.project(pose.transform_point(*p).as_dvec3()).unwrap();
                (u, v)
            })
            .collect();
        let width = pts.iter().map(|p| p.0).fold(f64::MIN, f64::max)
            - pts.iter().map(|p| p.0).fold(f64::MAX, f64::min);
        let area = hull_area(pts);
        let count = f.mask_count(3) as f64;
        assert!(
            (count - area).abs() <= width,
            "cube {k}: {count} pixels vs projected area {area:.1} (a row is {width:.0} px)"
        );
    }
}

#[test]
fn textures_are_perspective_correct() {
    // A 1 m square tilted 50° away, left half red and right half green in texture space; the
    // boundary (u = 0.5) must fall where the 3-D midline projects, not at the screen midpoint.
    let mut tex = Vec::new();
    for _ in 0..2 {
        tex.extend_from_slice(&[255, 0, 0, 0, 255, 0]);
    }
    let texture = Arc::new(Texture::from_rgb8(2, 2, &tex));
    let mesh = Mesh {
        positions: vec![
            Vec3::new(-0.5, -0.5, 0.0),
            Vec3::new(0.5, -0.5, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(-0.5, 0.5, 0.0),
        ],
        normals: Vec::new(),
        uvs: vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(0.0, 1.0),
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    // Tilt about world y so x recedes from the camera.
    let pose = Pose32::new(Quat::from_rotation_y(0.87), Vec3::ZERO);
    let quad = Instance {
        mesh: Arc::new(mesh),
        world_from_local: pose,
        albedo: Albedo::Texture(texture, Vec3::ONE),
        mask_id: 1,
        casts_shadow: false,
    };
    let cam = Camera::looking_down(Intrinsics::reference(), DVec3::ZERO, 1.2, 0.0, 0.0);
    let f = render(&cam, &[quad], &no_shadow());
    let row = 240usize;
    let (mid_u, _, _) = cam
        .project(pose.transform_point(Vec3::ZERO).as_dvec3())
        .unwrap();
    let (u_left, _, _) = cam
        .project(pose.transform_point(Vec3::new(-0.5, 0.0, 0.0)).as_dvec3())
        .unwrap();
    let (u_right, _, _) = cam
        .project(pose.transform_point(Vec3::new(0.5, 0.0, 0.0)).as_dvec3())
        .unwrap();
    let screen_mid = f64::midpoint(u_left, u_right);
    assert!(
        (mid_u - screen_mid).abs() > 10.0,
        "the test needs visible perspective"
    );
    let first_green = (0..640)
        .find(|&u| {
            let p = &f.rgb[(row * 640 + u) * 3..(row * 640 + u) * 3 + 3];
            p[1] > p[0] && f.mask[row * 640 + u] == 1
        })
        .expect("green half visible");
    assert!(
        (first_green as f64 - mid_u).abs() <= 1.0,
        "texture boundary at {first_green}, 3-D midline projects to {mid_u:.1} (screen midpoint {screen_mid:.1})"
    );
}

#[test]
fn the_sun_casts_shadows_away_from_itself() {
    let ground = Instance {
        casts_shadow: false,
        ..instance(raster::ground_quad(5.0), Pose32::IDENTITY, 0)
    };
    let ball = instance(
        raster::uv_sphere(0.03, 64),
        Pose32::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 0.06)),
        1,
    );
    let cam = Camera::looking_down(Intrinsics::d435_color(), DVec3::ZERO, 0.5, 0.0, 0.0);
    let light = Lighting {
        sun_azimuth_rad: 0.0, // sun towards +x: shadow towards −x
        sun_elevation_rad: 45f64.to_radians(),
        ..Lighting::default()
    };
    let f = render(&cam, &[ground, ball], &light);
    let lum = |x: f64, y: f64| {
        let (u, v, _) = cam.project(DVec3::new(x, y, 0.0)).unwrap();
        let i = (v.round() as usize * 640 + u.round() as usize) * 3;
        f.rgb[i..i + 3].iter().map(|&c| u32::from(c)).sum::<u32>()
    };
    // The ball's shadow centre: its centre projected along the sun onto z = 0 (x = −0.06).
    let shadowed = lum(-0.06, 0.0);
    let lit_other_side = lum(0.06, 0.0);
    let lit_far = lum(-0.06, 0.1);
    // Only the (hemispherical) sky light reaches the shadow: after the tone curve that is
    // well under two thirds of the sunlit ground's brightness.
    assert!(
        shadowed * 3 < lit_other_side * 2,
        "shadow {shadowed} vs lit {lit_other_side}"
    );
    assert!(
        shadowed * 3 < lit_far * 2,
        "shadow {shadowed} vs lit {lit_far}"
    );
    assert!(
        lit_other_side.abs_diff(lit_far) < 40,
        "both lit: {lit_other_side} vs {lit_far}"
    );
}

#[test]
fn instance_mask_and_depth_order() {
    // A small box in front of a larger one: the nearer wins depth and mask.
    let cam = Camera::looking_down(Intrinsics::d435_color(), DVec3::ZERO, 0.5, 0.0, 0.0);
    let near = instance(
        raster::cuboid(Vec3::splat(0.02)),
        Pose32::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 0.1)),
        2,
    );
    let far = instance(raster::cuboid(Vec3::splat(0.05)), Pose32::IDENTITY, 1);
    let f = render(&cam, &[far, near], &no_shadow());
    let c = 240 * 640 + 320;
    assert_eq!(f.mask[c], 2);
    assert!((f64::from(f.depth_m[c]) - (0.5 - 0.12)).abs() < 1e-6);
    let side = 240 * 640 + 320 + 60; // 0.04 m to the side at 0.45 m: only the far box
    assert_eq!(f.mask[side], 1);
    assert!((f64::from(f.depth_m[side]) - 0.45).abs() < 1e-6);
    assert_eq!(f.mask[0], 0);
    assert_eq!(f.depth_m[0], 0.0, "no surface: depth 0 (invalid)");
}
