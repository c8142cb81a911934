//! Our own rasterizer: no GPU, no external process.
//!
//! A frame is drawn in three passes:
//! 1. **Shadow map.** The shadow casters are rasterised orthographically along the sun
//!    direction into a depth map covering the camera's ground footprint.
//! 2. **Visibility.** Every triangle is clipped against the near plane, projected and
//!    rasterised with edge functions (a consistent tie rule, so shared edges are drawn exactly
//!    once) into a z-buffer of 1/z (affine in screen space, so depth is perspective-correct
//!    and exact for planes) and a triangle-id buffer.
//! 3. **Shading** (deferred, once per pixel): the visible point is rebuilt from its depth,
//!    perspective-correct barycentrics come from the triangle's 3-D dual basis; normals and
//!    texture coordinates are interpolated, the albedo is looked up (constant, texture or the
//!    procedural regolith), lit by the sun (Lambert, shadow-mapped with 2×2 PCF) and a
//!    hemispherical ambient, optionally hazed with distance, tone-mapped and sRGB-encoded.
//!
//! Outputs: sRGB 8-bit RGB, camera-z depth in metres (0 = no surface) and an 8-bit instance
//! mask (each instance's `mask_id`, 0 = background).

use std::sync::{Arc, OnceLock};

use crate::camera::Camera;
use crate::math::{DVec3, Mat3, Pose32, Vec2, Vec3};

/// Closest distance drawn, metres (triangles are clipped there).
pub const NEAR_M: f32 = 0.005;

/// An RGB texture, stored as sRGB bytes (sampled into linear RGB).
#[derive(Debug, Clone)]
pub struct Texture {
    pub width: u32,
    pub height: u32,
    /// `width × height` sRGB texels, row 0 at the top of the image.
    pub texels: Vec<[u8; 3]>,
}

impl Texture {
    /// A texture from packed 8-bit RGB rows.
    pub fn from_rgb8(width: u32, height: u32, rgb: &[u8]) -> Texture {
        assert_eq!(rgb.len(), width as usize * height as usize * 3);
        Texture {
            width,
            height,
            texels: rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        }
    }

    /// Box-filters the texture down by a power of two until its larger side is at most
    /// `max_side` (textures of scanned objects are far larger than the object ever appears).
    pub fn downsampled(&self, max_side: u32) -> Texture {
        let mut t = self.clone();
        while t.width.max(t.height) > max_side && t.width >= 2 && t.height >= 2 {
            let (w, h) = (t.width / 2, t.height / 2);
            let mut texels = Vec::with_capacity(w as usize * h as usize);
            let lut = srgb_to_linear_lut();
            for y in 0..h {
                for x in 0..w {
                    let mut acc = [0f32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let s = t.texels[((2 * y + dy) * t.width + 2 * x + dx) as usize];
                        for c in 0..3 {
                            acc[c] += lut[s[c] as usize];
                        }
                    }
                    texels.push(acc.map(|a| linear_to_srgb8(a / 4.0)));
                }
            }
            t = Texture {
                width: w,
                height: h,
                texels,
            };
        }
        t
    }

    /// Nearest-texel lookup at OBJ texture coordinates (v = 0 at the bottom), wrapping.
    #[inline]
    fn sample(&self, uv: Vec2) -> Vec3 {
        let x = (uv.x - floor_i(uv.x) as f32) * self.width as f32;
        let y = (1.0 - (uv.y - floor_i(uv.y) as f32)) * self.height as f32;
        let xi = (x as u32).min(self.width - 1);
        let yi = (y as u32).min(self.height - 1);
        let t = self.texels[(yi * self.width + xi) as usize];
        let lut = srgb_to_linear_lut();
        Vec3::new(lut[t[0] as usize], lut[t[1] as usize], lut[t[2] as usize])
    }
}

/// What colours a surface (linear RGB reflectance).
#[derive(Debug, Clone)]
pub enum Albedo {
    Constant(Vec3),
    /// A texture at the mesh's texture coordinates, times a tint.
    Texture(Arc<Texture>, Vec3),
    /// The procedural regolith at the world x-y position, shifted by a per-scene offset.
    Regolith {
        offset_m: Vec2,
        tint: Vec3,
    },
}

/// A triangle mesh in its local frame.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub positions: Vec<Vec3>,
    /// Per-vertex unit normals (same length as `positions`), or empty for flat shading.
    pub normals: Vec<Vec3>,
    /// Per-vertex texture coordinates, or empty.
    pub uvs: Vec<Vec2>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Area-weighted vertex normals from the triangles (counter-clockwise = outward).
    pub fn compute_smooth_normals(&mut self) {
        let mut n = vec![Vec3::ZERO; self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let f = (b - a).cross(c - a);
            for &i in t {
                n[i as usize] += f;
            }
        }
        self.normals = n
            .into_iter()
            .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
            .collect();
    }

    /// Axis-aligned bounds `(min, max)` of the vertices.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.positions.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        )
    }
}

/// A mesh placed in the world.
#[derive(Debug, Clone)]
pub struct Instance {
    pub mesh: Arc<Mesh>,
    pub world_from_local: Pose32,
    pub albedo: Albedo,
    /// Value in the instance mask (0 = not an object).
    pub mask_id: u8,
    /// Whether it is drawn into the shadow map (a flat ground cannot shadow anything).
    pub casts_shadow: bool,
}

/// Dust haze: exponential attenuation with distance towards a haze colour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Haze {
    /// Linear RGB of the haze.
    pub rgb: Vec3,
    /// Extinction coefficient, 1/m.
    pub extinction_per_m: f32,
}

/// The sun, the sky and the air.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Azimuth of the sun, radians counter-clockwise from world +x about +z.
    pub sun_azimuth_rad: f64,
    /// Elevation of the sun above the horizon, radians.
    pub sun_elevation_rad: f64,
    /// Linear RGB irradiance of the sun on a surface facing it.
    pub sun_rgb: Vec3,
    /// Linear RGB irradiance of the sky on an upward surface.
    pub ambient_rgb: Vec3,
    /// Colour where a ray hits nothing.
    pub sky_rgb: Vec3,
    pub haze: Option<Haze>,
    /// Shadow-map size, texels a side (0 = no shadows).
    pub shadow_map_px: u32,
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            sun_azimuth_rad: 0.6,
            sun_elevation_rad: 25f64.to_radians(),
            sun_rgb: Vec3::new(2.3, 2.15, 1.95),
            ambient_rgb: Vec3::new(0.42, 0.32, 0.24),
            sky_rgb: Vec3::new(0.62, 0.42, 0.28),
            haze: None,
            shadow_map_px: 1024,
        }
    }
}

impl Lighting {
    /// Unit vector towards the sun, world frame.
    pub fn sun_direction(&self) -> DVec3 {
        let (sa, ca) = self.sun_azimuth_rad.sin_cos();
        let (se, ce) = self.sun_elevation_rad.sin_cos();
        DVec3::new(ce * ca, ce * sa, se)
    }
}

/// One rendered view.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Row-major sRGB, 3 bytes a pixel.
    pub rgb: Vec<u8>,
    /// Row-major camera-z depth, metres; 0 where no surface was hit.
    pub depth_m: Vec<f32>,
    /// Row-major instance mask (`mask_id` of the visible instance, 0 = background).
    pub mask: Vec<u8>,
}

impl Frame {
    fn resize(&mut self, width: u32, height: u32) {
        let n = width as usize * height as usize;
        self.width = width;
        self.height = height;
        self.rgb.resize(n * 3, 0);
        self.depth_m.resize(n, 0.0);
        self.mask.resize(n, 0);
    }

    /// Number of pixels with mask value `id`.
    pub fn mask_count(&self, id: u8) -> usize {
        self.mask.iter().map(|&m| usize::from(m == id)).sum()
    }
}

const NO_TRI: u32 = u32::MAX;

/// A rasterised triangle: which instance and which of its triangles.
#[derive(Clone, Copy)]
struct TriRef {
    instance: u32,
    triangle: u32,
}

/// Per-triangle shading set-up, in the camera frame.
#[derive(Clone, Copy, Default)]
struct TriShade {
    v0: Vec3,
    /// Dual basis: barycentrics (b1, b2) of a point q are (q−v0)·d1, (q−v0)·d2.
    d1: Vec3,
    d2: Vec3,
    n: [Vec3; 3],
    uv: [Vec2; 3],
    smooth: bool,
}

/// The shadow map: orthographic depths along the sun direction.
#[derive(Default)]
struct ShadowMap {
    size: u32,
    /// Light frame (rows): right, up, forward (away from the sun), world coordinates.
    axes: [Vec3; 3],
    origin: Vec2,
    texel: Vec2,
    inv_texel: Vec2,
    /// Nearest-caster forward coordinate, negated (larger = nearer the sun); −∞ = empty.
    depth: Vec<f32>,
    /// The largest `depth` of each `SHADOW_TILE`² tile: a receiver nearer the sun than its
    /// tile's maximum is lit without reading `depth` (most of the ground).
    tile_max: Vec<f32>,
    tiles: usize,
    /// Texels written last frame, `[x0, y0, x1, y1]` inclusive (what the next clear resets).
    dirty: Option<[usize; 4]>,
    /// The written texels' light-frame rectangle `[x0, y0, x1, y1]`, metres: a receiver
    /// outside it is lit (one test for most of the ground).
    caster_rect: [f32; 4],
    bias: f32,
    active: bool,
}

const SHADOW_TILE_SHIFT: u32 = 4;

/// `floor` as an integer without a libm call (the x86-64 baseline has no `roundss`).
#[inline]
fn floor_i(x: f32) -> i64 {
    let i = x as i64;
    i - i64::from((i as f32) > x)
}

/// The rasterizer with its reusable buffers. One per thread.
#[derive(Default)]
pub struct Renderer {
    inv_z: Vec<f32>,
    tri_id: Vec<u32>,
    tris: Vec<TriRef>,
    shade_ready: Vec<bool>,
    shade: Vec<TriShade>,
    cam_verts: Vec<Vec3>,
    shadow: ShadowMap,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer").finish_non_exhaustive()
    }
}

/// Screen-space triangle set-up shared by both rasterisations: edge functions and one affine
/// attribute. Calls `write(pixel_index, value)` for every covered pixel centre.
#[inline]
fn raster_triangle<F: FnMut(usize, f32)>(
    p: [Vec2; 3],
    vals: [f32; 3],
    width: u32,
    height: u32,
    mut write: F,
) {
    let [p0, p1, p2] = p;
    let area = f64::from(p1.x - p0.x) * f64::from(p2.y - p0.y)
        - f64::from(p2.x - p0.x) * f64::from(p1.y - p0.y);
    if area.abs() < 1e-9 || !area.is_finite() {
        return;
    }
    // Edge i is opposite vertex i; each is computed from its endpoints in a canonical order
    // so a shared edge gives bit-exact opposite functions in its two triangles.
    let edge = |a: Vec2, b: Vec2| -> (f64, f64, f64, bool) {
        let (q, r, sign) = if (a.x, a.y) < (b.x, b.y) {
            (a, b, 1.0)
        } else {
            (b, a, -1.0)
        };
        let (qx, qy, rx, ry) = (
            f64::from(q.x),
            f64::from(q.y),
            f64::from(r.x),
            f64::from(r.y),
        );
        let dx = rx - qx;
        let dy = ry - qy;
        // E(x, y) = dx·(y − qy) − dy·(x − qx), oriented by `sign` and the triangle's winding.
        let (ea, eb, ec) = (-dy * sign, dx * sign, (dy * qx - dx * qy) * sign);
        let s = area.signum();
        let (ea, eb, ec) = (ea * s, eb * s, ec * s);
        // Tie rule: a pixel centre exactly on an edge belongs to the triangle whose inward
        // edge normal (ea, eb) points towards +x, or exactly +y.
        let tie = ea > 0.0 || (ea == 0.0 && eb > 0.0);
        (ea, eb, ec, tie)
    };
    let e = [edge(p1, p2), edge(p2, p0), edge(p0, p1)];
    let inv_area = 1.0 / area.abs();
    let va =
        (e[0].0 * f64::from(vals[0]) + e[1].0 * f64::from(vals[1]) + e[2].0 * f64::from(vals[2]))
            * inv_area;
    let vb =
        (e[0].1 * f64::from(vals[0]) + e[1].1 * f64::from(vals[1]) + e[2].1 * f64::from(vals[2]))
            * inv_area;
    let vc =
        (e[0].2 * f64::from(vals[0]) + e[1].2 * f64::from(vals[1]) + e[2].2 * f64::from(vals[2]))
            * inv_area;

    let min_x = p0.x.min(p1.x).min(p2.x);
    let max_x = p0.x.max(p1.x).max(p2.x);
    let min_y = p0.y.min(p1.y).min(p2.y);
    let max_y = p0.y.max(p1.y).max(p2.y);
    if max_x < 0.0 || max_y < 0.0 || min_x > (width - 1) as f32 || min_y > (height - 1) as f32 {
        return;
    }
    let x0 = min_x.ceil().max(0.0) as i64;
    let x1 = (max_x.floor() as i64).min(i64::from(width) - 1);
    let y0 = min_y.ceil().max(0.0) as i64;
    let y1 = (max_y.floor() as i64).min(i64::from(height) - 1);
    let w = width as usize;
    for y in y0..=y1 {
        let yf = y as f64;
        let r = [
            e[0].1 * yf + e[0].2,
            e[1].1 * yf + e[1].2,
            e[2].1 * yf + e[2].2,
        ];
        // The span where all three edge functions are non-negative.
        let mut lo = x0 as f64;
        let mut hi = x1 as f64;
        let mut empty = false;
        for i in 0..3 {
            let a = e[i].0;
            if a > 0.0 {
                lo = lo.max(-r[i] / a);
            } else if a < 0.0 {
                hi = hi.min(-r[i] / a);
            } else if r[i] < 0.0 || (r[i] == 0.0 && !e[i].3) {
                empty = true;
            }
        }
        if empty || lo > hi + 1e-6 {
            continue;
        }
        let xs = ((lo - 1e-6).ceil() as i64).max(x0);
        let xe = ((hi + 1e-6).floor() as i64).min(x1);
        let row = y as usize * w;
        let vrow = vb * yf + vc;
        for x in xs..=xe {
            let xf = x as f64;
            let mut inside = true;
            for i in 0..3 {
                let ev = e[i].0 * xf + r[i];
                inside &= ev > 0.0 || (ev == 0.0 && e[i].3);
            }
            if inside {
                write(row + x as usize, (va * xf + vrow) as f32);
            }
        }
    }
}

/// Clips a camera-frame triangle against `z = NEAR_M`; returns up to 4 vertices.
fn clip_near(v: [Vec3; 3], out: &mut [Vec3; 4]) -> usize {
    let mut n = 0;
    for i in 0..3 {
        let a = v[i];
        let b = v[(i + 1) % 3];
        let ina = a.z >= NEAR_M;
        let inb = b.z >= NEAR_M;
        if ina {
            out[n] = a;
            n += 1;
        }
        if ina != inb {
            let t = (NEAR_M - a.z) / (b.z - a.z);
            out[n] = a + (b - a) * t;
            n += 1;
        }
    }
    n
}

impl Renderer {
    pub fn new() -> Renderer {
        Renderer::default()
    }

    /// Renders `scene` seen by `camera` under `light` into `frame` (resized as needed).
    pub fn render(
        &mut self,
        camera: &Camera,
        scene: &[Instance],
        light: &Lighting,
        frame: &mut Frame,
    ) {
        let k = camera.intrinsics;
        let (w, h) = (k.width_px, k.height_px);
        let n = k.len();
        frame.resize(w, h);
        self.inv_z.clear();
        self.inv_z.resize(n, 0.0);
        self.tri_id.clear();
        self.tri_id.resize(n, NO_TRI);
        self.tris.clear();

        self.build_shadow_map(camera, scene, light);

        // Visibility pass.
        let cam_rot_t = camera.world_rotation.transpose();
        let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
        for (ii, inst) in scene.iter().enumerate() {
            let (rot, trans) = camera_from_local(camera, &inst.world_from_local, cam_rot_t);
            self.cam_verts.clear();
            self.cam_verts
                .extend(inst.mesh.positions.iter().map(|&p| rot * p + trans));
            let verts = &self.cam_verts;
            for (ti, t) in inst.mesh.triangles.iter().enumerate() {
                let v = [
                    verts[t[0] as usize],
                    verts[t[1] as usize],
                    verts[t[2] as usize],
                ];
                if v[0].z < NEAR_M && v[1].z < NEAR_M && v[2].z < NEAR_M {
                    continue;
                }
                let id = self.tris.len() as u32;
                let mut poly = [Vec3::ZERO; 4];
                let m = if v[0].z >= NEAR_M && v[1].z >= NEAR_M && v[2].z >= NEAR_M {
                    poly[..3].copy_from_slice(&v);
                    3
                } else {
                    clip_near(v, &mut poly)
                };
                let proj = |q: Vec3| Vec2::new(fx * q.x / q.z + cx, fy * q.y / q.z + cy);
                let mut drew = false;
                for j in 1..m.saturating_sub(1) {
                    let (a, b, c) = (poly[0], poly[j], poly[j + 1]);
                    let inv_z = &mut self.inv_z;
                    let tri_id = &mut self.tri_id;
                    raster_triangle(
                        [proj(a), proj(b), proj(c)],
                        [1.0 / a.z, 1.0 / b.z, 1.0 / c.z],
                        w,
                        h,
                        |i, wv| {
                            if wv > inv_z[i] {
                                inv_z[i] = wv;
                                tri_id[i] = id;
                            }
                        },
                    );
                    drew = true;
                }
                if drew {
                    self.tris.push(TriRef {
                        instance: ii as u32,
                        triangle: ti as u32,
                    });
                }
            }
        }

        self.shade_pass(camera, scene, light, frame);
    }

    fn build_shadow_map(&mut self, camera: &Camera, scene: &[Instance], light: &Lighting) {
        let sm = &mut self.shadow;
        sm.active = false;
        if light.shadow_map_px == 0 || light.sun_elevation_rad <= 0.0 {
            return;
        }
        let s = light.sun_direction();
        let fwd = -s;
        let right = fwd.cross(DVec3::Z).try_normalize().unwrap_or(DVec3::X);
        let up = right.cross(fwd);
        sm.axes = [right.as_vec3(), up.as_vec3(), fwd.as_vec3()];
        // Receivers: the camera's footprint, between the lowest and highest geometry in view.
        let (mut zlo, mut zhi) = (f32::INFINITY, f32::NEG_INFINITY);
        let mut any_caster = false;
        for inst in scene {
            let (lo, hi) = world_bounds(inst);
            zlo = zlo.min(lo.z);
            zhi = zhi.max(hi.z);
            any_caster |= inst.casts_shadow;
        }
        if !any_caster || !zlo.is_finite() {
            return;
        }
        let mut corners = Vec::with_capacity(8);
        for z in [f64::from(zlo), f64::from(zhi)] {
            if let Some(c) = camera.footprint_on_plane(z) {
                corners.extend_from_slice(&c);
            } else {
                // The horizon is in view: cover a fixed square around the camera.
                let p = camera.position_m;
                for (dx, dy) in [(-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0)] {
                    corners.push(DVec3::new(p.x + dx, p.y + dy, z));
                }
            }
        }
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        for c in &corners {
            let q = Vec2::new(right.dot(*c) as f32, up.dot(*c) as f32);
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let size = light.shadow_map_px;
        let pad = (hi - lo) * 0.02;
        lo -= pad;
        hi += pad;
        sm.size = size;
        sm.origin = lo;
        sm.texel = (hi - lo) / size as f32;
        sm.inv_texel = Vec2::ONE / sm.texel;
        sm.bias = 1.5 * sm.texel.max_element();
        let n = size as usize;
        if sm.depth.len() == n * n {
            if let Some([x0, y0, x1, y1]) = sm.dirty {
                for y in y0..=y1 {
                    sm.depth[y * n + x0..=y * n + x1].fill(f32::NEG_INFINITY);
                }
            }
        } else {
            sm.depth.clear();
            sm.depth.resize(n * n, f32::NEG_INFINITY);
        }
        sm.dirty = None;
        sm.tiles = n.div_ceil(1 << SHADOW_TILE_SHIFT);
        sm.tile_max.clear();
        sm.tile_max.resize(sm.tiles * sm.tiles, f32::NEG_INFINITY);
        sm.active = true;
        let to_light = Mat3::from_cols(sm.axes[0], sm.axes[1], sm.axes[2]).transpose();
        for inst in scene.iter().filter(|i| i.casts_shadow) {
            let rot = to_light * inst.world_from_local.rotation;
            let trans = to_light * inst.world_from_local.translation;
            self.cam_verts.clear();
            self.cam_verts
                .extend(inst.mesh.positions.iter().map(|&p| rot * p + trans));
            let inv_texel = Vec2::ONE / sm.texel;
            for t in &inst.mesh.triangles {
                let v = t.map(|i| self.cam_verts[i as usize]);
                let px =
                    v.map(|q| (Vec2::new(q.x, q.y) - sm.origin) * inv_texel - Vec2::splat(0.5));
                let depth = &mut sm.depth;
                let tile_max = &mut sm.tile_max;
                let tiles = sm.tiles;
                let dirty = &mut sm.dirty;
                raster_triangle(px, v.map(|q| -q.z), size, size, |i, d| {
                    if d > depth[i] {
                        depth[i] = d;
                        let (x, y) = (i % n, i / n);
                        let t = (y >> SHADOW_TILE_SHIFT) * tiles + (x >> SHADOW_TILE_SHIFT);
                        tile_max[t] = tile_max[t].max(d);
                        *dirty = Some(match *dirty {
                            None => [x, y, x, y],
                            Some([x0, y0, x1, y1]) => [x0.min(x), y0.min(y), x1.max(x), y1.max(y)],
                        });
                    }
                });
            }
        }
        // Padded by two texels for the 2×2 filter.
        sm.caster_rect = match sm.dirty {
            None => [
                f32::INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NEG_INFINITY,
            ],
            Some([x0, y0, x1, y1]) => [
                sm.origin.x + (x0 as f32 - 1.5) * sm.texel.x,
                sm.origin.y + (y0 as f32 - 1.5) * sm.texel.y,
                sm.origin.x + (x1 as f32 + 2.5) * sm.texel.x,
                sm.origin.y + (y1 as f32 + 2.5) * sm.texel.y,
            ],
        };
    }
}

impl ShadowMap {
    /// Fraction of sunlight reaching a point at light-frame coordinates `l` (right, up,
    /// forward), with 2×2 percentage-closer filtering.
    #[inline]
    fn sunlit_light(&self, l: Vec3) -> f32 {
        let sm = self;
        let r = &sm.caster_rect;
        if l.x < r[0] || l.y < r[1] || l.x > r[2] || l.y > r[3] {
            return 1.0;
        }
        let q = Vec2::new(l.x, l.y);
        let d = -l.z + sm.bias;
        let t = (q - sm.origin) * sm.inv_texel - Vec2::splat(0.5);
        let (ix, iy) = (floor_i(t.x), floor_i(t.y));
        let (fx, fy) = (t.x - ix as f32, t.y - iy as f32);
        let size = sm.size as i64;
        // The tiles of the 2×2 footprint: nothing there nearer the sun → lit.
        let tiles = sm.tiles as i64;
        let tile = |tx: i64, ty: i64| -> f32 {
            if tx < 0 || ty < 0 || tx >= tiles || ty >= tiles {
                f32::NEG_INFINITY
            } else {
                sm.tile_max[(ty * tiles + tx) as usize]
            }
        };
        let (tx0, ty0) = (ix >> SHADOW_TILE_SHIFT, iy >> SHADOW_TILE_SHIFT);
        let (tx1, ty1) = ((ix + 1) >> SHADOW_TILE_SHIFT, (iy + 1) >> SHADOW_TILE_SHIFT);
        let mut nearest = tile(tx0, ty0);
        if tx1 != tx0 || ty1 != ty0 {
            for t in [tile(tx1, ty0), tile(tx0, ty1), tile(tx1, ty1)] {
                if t > nearest {
                    nearest = t;
                }
            }
        }
        if nearest <= d {
            return 1.0;
        }
        let lit = |x: i64, y: i64| -> f32 {
            if x < 0 || y < 0 || x >= size || y >= size {
                1.0
            } else if sm.depth[(y * size + x) as usize] > d {
                0.0
            } else {
                1.0
            }
        };
        let a = lit(ix, iy) * (1.0 - fx) + lit(ix + 1, iy) * fx;
        let b = lit(ix, iy + 1) * (1.0 - fx) + lit(ix + 1, iy + 1) * fx;
        a * (1.0 - fy) + b * fy
    }
}

impl Renderer {
    fn setup_shade(camera: &Camera, scene: &[Instance], tri: TriRef) -> TriShade {
        let inst = &scene[tri.instance as usize];
        let mesh = &inst.mesh;
        let t = mesh.triangles[tri.triangle as usize];
        let (rot, trans) = camera_from_local(
            camera,
            &inst.world_from_local,
            camera.world_rotation.transpose(),
        );
        let v = t.map(|i| rot * mesh.positions[i as usize] + trans);
        let e1 = v[1] - v[0];
        let e2 = v[2] - v[0];
        let d11 = e1.dot(e1);
        let d12 = e1.dot(e2);
        let d22 = e2.dot(e2);
        let den = d11 * d22 - d12 * d12;
        let inv = if den.abs() > 0.0 { 1.0 / den } else { 0.0 };
        let face = e1.cross(e2).try_normalize().unwrap_or(Vec3::NEG_Z);
        // Two-sided: a face seen from behind is lit as its front.
        let flip = if face.dot(v[0]) > 0.0 { -1.0 } else { 1.0 };
        let smooth = !mesh.normals.is_empty();
        let n = if smooth {
            t.map(|i| rot * mesh.normals[i as usize] * flip)
        } else {
            [face * flip; 3]
        };
        let uv = if mesh.uvs.is_empty() {
            [Vec2::ZERO; 3]
        } else {
            t.map(|i| mesh.uvs[i as usize])
        };
        TriShade {
            v0: v[0],
            d1: (e1 * d22 - e2 * d12) * inv,
            d2: (e2 * d11 - e1 * d12) * inv,
            n,
            uv,
            smooth,
        }
    }

    fn shade_pass(
        &mut self,
        camera: &Camera,
        scene: &[Instance],
        light: &Lighting,
        frame: &mut Frame,
    ) {
        let k = camera.intrinsics;
        let w = k.width_px as usize;
        let ntri = self.tris.len();
        self.shade_ready.clear();
        self.shade_ready.resize(ntri, false);
        self.shade.resize(ntri, TriShade::default());
        let rc = camera.world_rotation.as_mat3();
        let rct = rc.transpose();
        let cam_pos = camera.position_m.as_vec3();
        let sun_cam = rct * light.sun_direction().as_vec3();
        let up_cam = rct * Vec3::Z;
        let xs: Vec<f32> = (0..k.width_px)
            .map(|u| ((f64::from(u) - k.cx) / k.fx) as f32)
            .collect();
        let sky = encode_rgb(light.sky_rgb);
        let regolith = regolith_texture();
        let tone = tone_lut();
        let haze = light.haze;
        // Light frame rows, and the world ray of pixel (u, v) = rc·(xn, yn, 1), both affine in
        // xn along a row: everything the ground needs comes from a few multiply-adds a pixel.
        let sm_axes = self.shadow.axes;
        let to_light = |v: Vec3| Vec3::new(sm_axes[0].dot(v), sm_axes[1].dot(v), sm_axes[2].dot(v));
        let cam_l = to_light(cam_pos);
        let col_l = to_light(rc.x_axis);
        let off_scale = self.shadow.texel.max_element() * 1.5;
        let shadows = self.shadow.active;
        let Renderer {
            inv_z,
            tri_id,
            tris,
            shade_ready,
            shade,
            shadow,
            ..
        } = self;
        let shadow = &*shadow;
        let mut last = usize::MAX;
        // Per-triangle values, refreshed when the triangle changes.
        let mut smooth = false;
        let mut textured = false;
        let mut mask_id = 0u8;
        let mut flat_ndl = 0.0f32;
        let mut flat_sky = 0.0f32;
        let mut flat_off_l = Vec3::ZERO;
        let no_albedo = Albedo::Constant(Vec3::ONE);
        let mut albedo_kind = &no_albedo;
        for v in 0..k.height_px as usize {
            let yn = ((v as f64 - k.cy) / k.fy) as f32;
            let ray_base = rc.y_axis * yn + rc.z_axis;
            let ray_base_l = to_light(ray_base);
            let row = v * w;
            let pixels = tri_id[row..row + w]
                .iter()
                .zip(&inv_z[row..row + w])
                .zip(frame.depth_m[row..row + w].iter_mut())
                .zip(frame.mask[row..row + w].iter_mut())
                .zip(frame.rgb[3 * row..3 * (row + w)].chunks_exact_mut(3))
                .zip(&xs);
            for (((((&id, &iz), depth_out), mask_out), rgb_out), &xn) in pixels {
                if id == NO_TRI {
                    *depth_out = 0.0;
                    *mask_out = 0;
                    rgb_out.copy_from_slice(&sky);
                    continue;
                }
                let z = 1.0 / iz;
                let id = id as usize;
                if id != last {
                    if !shade_ready[id] {
                        shade[id] = Self::setup_shade(camera, scene, tris[id]);
                        shade_ready[id] = true;
                    }
                    last = id;
                    let ts = &shade[id];
                    let inst = &scene[tris[id].instance as usize];
                    mask_id = inst.mask_id;
                    albedo_kind = &inst.albedo;
                    textured = matches!(inst.albedo, Albedo::Texture(..));
                    smooth = ts.smooth;
                    let n = ts.n[0];
                    flat_ndl = n.dot(sun_cam).max(0.0);
                    flat_sky = 0.6 + 0.4 * n.dot(up_cam);
                    flat_off_l = to_light(rc * n * off_scale);
                }
                let ts = &shade[last];
                let ray = ray_base + rc.x_axis * xn;
                let (b0, b1, b2) = if smooth || textured {
                    let q = Vec3::new(xn * z, yn * z, z) - ts.v0;
                    let b1 = q.dot(ts.d1);
                    let b2 = q.dot(ts.d2);
                    (1.0 - b1 - b2, b1, b2)
                } else {
                    (1.0, 0.0, 0.0)
                };
                let (ndl, sky_w, off_l) = if smooth {
                    let n = (ts.n[0] * b0 + ts.n[1] * b1 + ts.n[2] * b2).normalize_or(ts.n[0]);
                    (
                        n.dot(sun_cam).max(0.0),
                        0.6 + 0.4 * n.dot(up_cam),
                        to_light(rc * n * off_scale),
                    )
                } else {
                    (flat_ndl, flat_sky, flat_off_l)
                };
                let albedo = match albedo_kind {
                    Albedo::Constant(c) => *c,
                    Albedo::Texture(tex, tint) => {
                        tex.sample(ts.uv[0] * b0 + ts.uv[1] * b1 + ts.uv[2] * b2) * *tint
                    }
                    Albedo::Regolith { offset_m, tint } => {
                        let p_world = cam_pos + ray * z;
                        regolith.sample(Vec2::new(p_world.x, p_world.y) + *offset_m) * *tint
                    }
                };
                let lit = if ndl <= 0.0 {
                    0.0
                } else if shadows {
                    // Light-space position (normal-offset against acne), affine in xn.
                    shadow.sunlit_light(cam_l + (ray_base_l + col_l * xn) * z + off_l)
                } else {
                    1.0
                };
                let mut c = albedo * (light.sun_rgb * (ndl * lit) + light.ambient_rgb * sky_w);
                if let Some(hz) = haze {
                    let dist = z * Vec3::new(xn, yn, 1.0).length();
                    let tr = (-hz.extinction_per_m * dist).exp();
                    c = c * tr + hz.rgb * (1.0 - tr);
                }
                *depth_out = z;
                *mask_out = mask_id;
                rgb_out[0] = tone.map(c.x);
                rgb_out[1] = tone.map(c.y);
                rgb_out[2] = tone.map(c.z);
            }
        }
    }
}

/// `camera_from_local` rotation and translation (single precision, composed in double).
fn camera_from_local(
    camera: &Camera,
    world_from_local: &Pose32,
    cam_rot_t: crate::math::DMat3,
) -> (Mat3, Vec3) {
    let rot = cam_rot_t * world_from_local.rotation.as_dmat3();
    let trans = cam_rot_t * (world_from_local.translation.as_dvec3() - camera.position_m);
    (rot.as_mat3(), trans.as_vec3())
}

fn world_bounds(inst: &Instance) -> (Vec3, Vec3) {
    let (lo, hi) = inst.mesh.bounds();
    if !lo.is_finite() {
        return (lo, hi);
    }
    let mut out = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for i in 0..8 {
        let c = Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        let p = inst.world_from_local.transform_point(c);
        out = (out.0.min(p), out.1.max(p));
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Colour.

fn srgb_to_linear_lut() -> &'static [f32; 256] {
    static LUT: OnceLock<[f32; 256]> = OnceLock::new();
    LUT.get_or_init(|| {
        std::array::from_fn(|i| {
            let c = i as f32 / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        })
    })
}

/// Linear [0, 1] → sRGB byte.
pub fn linear_to_srgb8(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Exposure of the tone curve `1 − exp(−exposure · c)`.
const EXPOSURE: f32 = 1.6;

/// Tone curve and sRGB encoding in one table over linear radiance [0, `TONE_MAX`].
struct ToneLut {
    table: Box<[u8; TONE_N]>,
    scale: f32,
}

const TONE_MAX: f32 = 4.0;
const TONE_N: usize = 4096;

impl ToneLut {
    #[inline]
    fn map(&self, c: f32) -> u8 {
        let i = (c.max(0.0) * self.scale) as usize;
        self.table[i.min(TONE_N - 1)]
    }
}

fn tone_lut() -> &'static ToneLut {
    static LUT: OnceLock<ToneLut> = OnceLock::new();
    LUT.get_or_init(|| ToneLut {
        table: Box::new(std::array::from_fn(|i| {
            let c = (i as f32 + 0.5) / TONE_N as f32 * TONE_MAX;
            linear_to_srgb8(1.0 - (-EXPOSURE * c).exp())
        })),
        scale: TONE_N as f32 / TONE_MAX,
    })
}

fn encode_rgb(c: Vec3) -> [u8; 3] {
    let t = tone_lut();
    [t.map(c.x), t.map(c.y), t.map(c.z)]
}

// ---------------------------------------------------------------------------------------------
// Procedural regolith.

/// A tileable regolith albedo texture (linear RGB), sampled at world metres.
pub struct Regolith {
    size: usize,
    texels_per_metre: f32,
    /// Linear RGB, quantised to bytes of `REGOLITH_MAX / 255` (1 MiB: stays in cache).
    texels: Vec<[u8; 4]>,
    /// Smooth brightness factors for the coarse layer (byte / 160: 0.55…1.45).
    coarse: Vec<u8>,
    /// log2 of `size`.
    shift: u32,
}

const REGOLITH_MAX: f32 = 0.5;
const COARSE_SHIFT: u32 = 9;

impl Regolith {
    /// Two scales: the fine tile, times a smooth low-frequency brightness sampled at an
    /// irrational ratio and a quarter turn, so the repetition does not show.
    #[inline]
    fn sample(&self, xy: Vec2) -> Vec3 {
        let fine = self.at(xy * self.texels_per_metre);
        let t = Vec2::new(xy.y, -xy.x) * (self.texels_per_metre * (1.0 / 7.31)) + 0.37;
        let m = (1i64 << COARSE_SHIFT) - 1;
        let (x, y) = (floor_i(t.x) & m, floor_i(t.y) & m);
        let c = self.coarse[((y << COARSE_SHIFT) | x) as usize];
        fine * (f32::from(c) * (1.0 / 160.0))
    }

    #[inline]
    fn at(&self, t: Vec2) -> Vec3 {
        let m = self.size as i64 - 1;
        let x = floor_i(t.x) & m;
        let y = floor_i(t.y) & m;
        let c = self.texels[((y << self.shift) | x) as usize];
        Vec3::new(f32::from(c[0]), f32::from(c[1]), f32::from(c[2])) * (REGOLITH_MAX / 255.0)
    }
}

fn hash2(x: i64, y: i64, seed: u64) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Periodic value noise in [0, 1] with period `period` cells.
fn value_noise(x: f32, y: f32, period: i64, seed: u64) -> f32 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let (xi, yi) = (xi as i64, yi as i64);
    let s = |v: f32| v * v * (3.0 - 2.0 * v);
    let (sx, sy) = (s(fx), s(fy));
    let g = |a: i64, b: i64| hash2(a.rem_euclid(period), b.rem_euclid(period), seed);
    let a = g(xi, yi) * (1.0 - sx) + g(xi + 1, yi) * sx;
    let b = g(xi, yi + 1) * (1.0 - sx) + g(xi + 1, yi + 1) * sx;
    a * (1.0 - sy) + b * sy
}

/// The regolith tile: fractal noise for dust and sand tone, plus scattered pebbles and grit.
pub fn regolith_texture() -> &'static Regolith {
    static TEX: OnceLock<Regolith> = OnceLock::new();
    TEX.get_or_init(|| {
        let size = 512usize; // A power of two (wrapping by mask).
        let base = Vec3::new(0.30, 0.155, 0.075); // Linear: a butterscotch Martian soil.
        let dark = Vec3::new(0.12, 0.07, 0.045);
        let light = Vec3::new(0.42, 0.24, 0.13);
        let mut texels = vec![Vec3::ZERO; size * size];
        for y in 0..size {
            for x in 0..size {
                let mut f = 0.0;
                let mut amp = 0.5;
                let mut cells = 8i64;
                for o in 0..5u64 {
                    let sc = cells as f32 / size as f32;
                    f += amp * value_noise(x as f32 * sc, y as f32 * sc, cells, 11 + o);
                    amp *= 0.5;
                    cells *= 2;
                }
                let grit = hash2(x as i64, y as i64, 99);
                let mut c = base * (0.7 + 0.6 * f);
                if grit > 0.985 {
                    c = dark;
                } else if grit < 0.01 {
                    c = light;
                }
                texels[y * size + x] = c;
            }
        }
        // Pebbles: small dark and light discs.
        for k in 0..1400u64 {
            let cx = hash2(k as i64, 1, 7) * size as f32;
            let cy = hash2(k as i64, 2, 7) * size as f32;
            let r = 1.0 + 4.0 * hash2(k as i64, 3, 7).powi(3);
            let tone = if hash2(k as i64, 4, 7) < 0.6 {
                dark * 1.3
            } else {
                light
            };
            let ri = r.ceil() as i64;
            for dy in -ri..=ri {
                for dx in -ri..=ri {
                    let d2 = (dx * dx + dy * dy) as f32;
                    if d2 <= r * r {
                        let xx = (cx as i64 + dx).rem_euclid(size as i64) as usize;
                        let yy = (cy as i64 + dy).rem_euclid(size as i64) as usize;
                        let shade = 1.0 - 0.35 * (d2 / (r * r + 1e-3));
                        texels[yy * size + xx] = tone * shade;
                    }
                }
            }
        }
        let cs = 1usize << COARSE_SHIFT;
        let mut coarse = vec![0u8; cs * cs];
        for y in 0..cs {
            for x in 0..cs {
                let mut f = 0.0;
                let mut amp = 0.5;
                let mut cells = 8i64;
                for o in 0..4u64 {
                    let sc = cells as f32 / cs as f32;
                    f += amp * value_noise(x as f32 * sc, y as f32 * sc, cells, 51 + o);
                    amp *= 0.5;
                    cells *= 2;
                }
                coarse[y * cs + x] = ((0.55 + 0.9 * f) * 160.0).round().clamp(0.0, 255.0) as u8;
            }
        }
        let q = |v: f32| (v / REGOLITH_MAX * 255.0).round().clamp(0.0, 255.0) as u8;
        Regolith {
            size,
            texels_per_metre: 1.0 / 0.0009,
            texels: texels.iter().map(|c| [q(c.x), q(c.y), q(c.z), 0]).collect(),
            coarse,
            shift: size.trailing_zeros(),
        }
    })
}

// ---------------------------------------------------------------------------------------------
// Simple meshes (tests, gallery, rocks are elsewhere).

/// A UV sphere of `radius` with `segments` around and `segments/2` rings, smooth normals.
pub fn uv_sphere(radius: f32, segments: u32) -> Mesh {
    let rings = (segments / 2).max(2);
    let mut m = Mesh::default();
    for r in 0..=rings {
        let th = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..=segments {
            let ph = std::f32::consts::TAU * s as f32 / segments as f32;
            let n = Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
            m.positions.push(n * radius);
            m.normals.push(n);
        }
    }
    let row = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let a = r * row + s;
            let b = a + row;
            m.triangles.push([a, b, a + 1]);
            m.triangles.push([a + 1, b, b + 1]);
        }
    }
    m
}

/// An axis-aligned box with half-extents `half`, flat-shaded, outward counter-clockwise.
pub fn cuboid(half: Vec3) -> Mesh {
    let mut m = Mesh::default();
    let c = |i: u32| {
        Vec3::new(
            if i & 1 == 0 { -half.x } else { half.x },
            if i & 2 == 0 { -half.y } else { half.y },
            if i & 4 == 0 { -half.z } else { half.z },
        )
    };
    m.positions = (0..8).map(c).collect();
    m.triangles = vec![
        [0, 2, 3],
        [0, 3, 1], // −z
        [4, 5, 7],
        [4, 7, 6], // +z
        [0, 1, 5],
        [0, 5, 4], // −y
        [2, 6, 7],
        [2, 7, 3], // +y
        [0, 4, 6],
        [0, 6, 2], // −x
        [1, 3, 7],
        [1, 7, 5], // +x
    ];
    m
}

/// A square in the plane z = 0 with half-size `half`, flat-shaded (normal +z).
pub fn ground_quad(half: f32) -> Mesh {
    Mesh {
        positions: vec![
            Vec3::new(-half, -half, 0.0),
            Vec3::new(half, -half, 0.0),
            Vec3::new(half, half, 0.0),
            Vec3::new(-half, half, 0.0),
        ],
        normals: Vec::new(),
        uvs: Vec::new(),
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    }
}
