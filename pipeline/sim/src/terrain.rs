//! Ground: flat planes, heightfields from a DEM (`.npy`), a 16-bit PNG heightmap or
//! procedural noise with craters; and scattered convex rocks.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::math::{Vec2, Vec3};
use crate::raster::Mesh;

/// Which ground a scene stands on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum GroundSpec {
    /// A flat plane in the reference system's plain brown.
    Plane,
    /// A flat plane with the procedural regolith albedo (the default).
    #[default]
    Regolith,
    /// A heightfield from a `.npy` float32 elevation grid in metres (row 0 = north = +y).
    Dem {
        /// The `.npy` file, relative to the pipeline file.
        path: PathBuf,
        /// Ground distance between DEM samples, metres (`HiRISE` DTM crops: about 1.01).
        metres_per_px: f64,
        /// Scene distance between samples, metres: the DEM becomes a scale model (default 0.01,
        /// a 1:101 model of a 1.01 m/px DEM). Heights shrink by the same factor, so slopes are kept.
        #[serde(default = "default_cell_m")]
        cell_m: f64,
        /// Extra factor on heights after scaling (default 1: true slopes).
        #[serde(default = "one")]
        vertical_scale: f64,
        /// Width of the mirrored rim around the grid, metres (default 0.15; 0 for none): the
        /// grid's own heights reflected at each edge, so a slope that runs down to an edge
        /// comes back up and an object rolling off the crop stops in the valley instead of
        /// falling off the patch.
        #[serde(default = "default_rim_m")]
        rim_m: f64,
    },
    /// A heightfield from a 16-bit (or 8-bit) grey PNG: height = value / max · `height_scale_m`.
    Heightmap {
        path: PathBuf,
        /// Scene distance between pixels, metres (default 0.01).
        #[serde(default = "default_cell_m")]
        cell_m: f64,
        /// Height of the brightest value, metres.
        height_scale_m: f64,
        /// Width of the mirrored rim, metres (default 0.15), as for `dem`.
        #[serde(default = "default_rim_m")]
        rim_m: f64,
    },
    /// Fractal value noise plus impact craters, new for every scene (from its seed).
    Procedural {
        /// Side of the square patch, metres (default 1.2).
        #[serde(default = "default_size_m")]
        size_m: f64,
        /// Grid spacing, metres (default 0.01).
        #[serde(default = "default_cell_m")]
        cell_m: f64,
        /// Peak-to-peak amplitude of the noise, metres (default 0.03).
        #[serde(default = "default_amplitude_m")]
        amplitude_m: f64,
        /// Octaves of noise (default 5); each halves the wavelength and the amplitude.
        #[serde(default = "default_octaves")]
        octaves: u32,
        /// Number of craters (default 4).
        #[serde(default = "default_craters")]
        craters: u32,
        /// Crater radius range, metres (default [0.03, 0.15]).
        #[serde(default = "default_crater_radius")]
        crater_radius_m: [f64; 2],
    },
}

fn default_cell_m() -> f64 {
    0.01
}
fn one() -> f64 {
    1.0
}
fn default_size_m() -> f64 {
    1.2
}
fn default_amplitude_m() -> f64 {
    0.03
}
fn default_octaves() -> u32 {
    5
}
fn default_craters() -> u32 {
    4
}
fn default_crater_radius() -> [f64; 2] {
    [0.03, 0.15]
}

impl GroundSpec {
    /// The name in `scenes.sim.terrain`.
    pub fn label(&self) -> String {
        match self {
            GroundSpec::Plane => "plane".into(),
            GroundSpec::Regolith => "regolith_plane".into(),
            GroundSpec::Dem { path, .. } => format!("dem:{}", file_name(path)),
            GroundSpec::Heightmap { path, .. } => format!("heightmap:{}", file_name(path)),
            GroundSpec::Procedural { .. } => "procedural".into(),
        }
    }

    /// The external file it reads, if any.
    pub fn source_path(&self) -> Option<&Path> {
        match self {
            GroundSpec::Dem { path, .. } | GroundSpec::Heightmap { path, .. } => Some(path),
            _ => None,
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(format!("ground.{name} must be positive, got {v}"))
            }
        };
        match self {
            GroundSpec::Plane | GroundSpec::Regolith => Ok(()),
            GroundSpec::Dem {
                metres_per_px,
                cell_m,
                vertical_scale,
                rim_m,
                ..
            } => {
                positive("metres_per_px", *metres_per_px)?;
                positive("cell_m", *cell_m)?;
                positive("vertical_scale", *vertical_scale)?;
                check_rim(*rim_m, *cell_m)
            }
            GroundSpec::Heightmap {
                cell_m,
                height_scale_m,
                rim_m,
                ..
            } => {
                positive("cell_m", *cell_m)?;
                positive("height_scale_m", *height_scale_m)?;
                check_rim(*rim_m, *cell_m)
            }
            GroundSpec::Procedural {
                size_m,
                cell_m,
                amplitude_m,
                crater_radius_m,
                ..
            } => {
                positive("size_m", *size_m)?;
                positive("cell_m", *cell_m)?;
                if size_m / cell_m > 4096.0 || size_m / cell_m < 2.0 {
                    return Err("ground: size_m / cell_m must be 2…4096".into());
                }
                if amplitude_m.is_nan() || *amplitude_m < 0.0 {
                    return Err("ground.amplitude_m must be ≥ 0".into());
                }
                if !(crater_radius_m[0] > 0.0 && crater_radius_m[0] <= crater_radius_m[1]) {
                    return Err(
                        "ground.crater_radius_m must be [min, max] with 0 < min ≤ max".into(),
                    );
                }
                Ok(())
            }
        }
    }
}

fn default_rim_m() -> f64 {
    0.15
}

fn check_rim(rim_m: f64, cell_m: f64) -> Result<(), String> {
    if !(rim_m.is_finite() && rim_m >= 0.0) {
        return Err(format!("ground.rim_m must be ≥ 0, got {rim_m}"));
    }
    if rim_m / cell_m > 4096.0 {
        return Err("ground: rim_m / cell_m must be at most 4096".into());
    }
    Ok(())
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Why a ground could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TerrainError {
    #[error("cannot read DEM {path}: {message}")]
    Dem { path: PathBuf, message: String },
    #[error("cannot read heightmap {path}: {message}")]
    Heightmap { path: PathBuf, message: String },
}

/// A regular grid of heights, vertex `(i, j)` at `origin + (i, j)·cell`, row-major by j.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightGrid {
    pub nx: usize,
    pub ny: usize,
    pub cell_m: f64,
    /// World x-y of vertex (0, 0).
    pub origin_m: [f64; 2],
    pub heights_m: Vec<f32>,
}

impl HeightGrid {
    /// A grid centred on the world origin from rows of heights (`rows[0]` = most +y).
    fn from_rows_north_up(nx: usize, ny: usize, cell_m: f64, rows: &[f32]) -> HeightGrid {
        let mut heights_m = vec![0.0; nx * ny];
        for r in 0..ny {
            let j = ny - 1 - r;
            heights_m[j * nx..(j + 1) * nx].copy_from_slice(&rows[r * nx..(r + 1) * nx]);
        }
        HeightGrid {
            nx,
            ny,
            cell_m,
            origin_m: [
                -((nx - 1) as f64) * cell_m / 2.0,
                -((ny - 1) as f64) * cell_m / 2.0,
            ],
            heights_m,
        }
    }

    /// The grid grown by `cells` on every side with its own heights mirrored at each edge
    /// (vertex `-k` takes the height of vertex `k`), its old vertices where they were. Mirror
    /// lines are where a slope down to an edge meets its reflection, so they are valleys for
    /// anything rolling off the old grid. A rim wider than the grid reflects again (the
    /// grid tiles in mirror images).
    pub fn with_mirrored_rim(&self, cells: usize) -> HeightGrid {
        fn reflect(k: isize, n: usize) -> usize {
            let period = 2 * (n as isize - 1);
            let m = k.rem_euclid(period);
            (if m < n as isize { m } else { period - m }) as usize
        }
        let (nx, ny) = (self.nx + 2 * cells, self.ny + 2 * cells);
        let mut heights_m = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            let sj = reflect(j as isize - cells as isize, self.ny);
            for i in 0..nx {
                let si = reflect(i as isize - cells as isize, self.nx);
                heights_m.push(self.h(si, sj));
            }
        }
        let pad = cells as f64 * self.cell_m;
        HeightGrid {
            nx,
            ny,
            cell_m: self.cell_m,
            origin_m: [self.origin_m[0] - pad, self.origin_m[1] - pad],
            heights_m,
        }
    }

    fn h(&self, i: usize, j: usize) -> f32 {
        self.heights_m[j * self.nx + i]
    }

    /// Height of the triangulated surface at world (x, y) (clamped to the grid). Each cell is
    /// split along its (i, j)–(i+1, j+1) diagonal, as [`HeightGrid::mesh`] draws it.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let gx = ((x - self.origin_m[0]) / self.cell_m).clamp(0.0, (self.nx - 1) as f64);
        let gy = ((y - self.origin_m[1]) / self.cell_m).clamp(0.0, (self.ny - 1) as f64);
        let i = (gx.floor() as usize).min(self.nx - 2);
        let j = (gy.floor() as usize).min(self.ny - 2);
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let h00 = f64::from(self.h(i, j));
        let h10 = f64::from(self.h(i + 1, j));
        let h01 = f64::from(self.h(i, j + 1));
        let h11 = f64::from(self.h(i + 1, j + 1));
        if fx >= fy {
            h00 + (h10 - h00) * fx + (h11 - h10) * fy
        } else {
            h00 + (h11 - h01) * fx + (h01 - h00) * fy
        }
    }

    /// Shifts all heights so the surface at world (0, 0) is at z = 0.
    fn centre_on_origin(&mut self) {
        let h0 = self.height_at(0.0, 0.0) as f32;
        for h in &mut self.heights_m {
            *h -= h0;
        }
    }

    /// The world extent `[x0, y0, x1, y1]`.
    pub fn extent(&self) -> [f64; 4] {
        [
            self.origin_m[0],
            self.origin_m[1],
            self.origin_m[0] + (self.nx - 1) as f64 * self.cell_m,
            self.origin_m[1] + (self.ny - 1) as f64 * self.cell_m,
        ]
    }

    /// The triangulated surface, smooth normals, counter-clockwise seen from above.
    pub fn mesh(&self) -> Mesh {
        let mut m = Mesh::default();
        for j in 0..self.ny {
            for i in 0..self.nx {
                m.positions.push(Vec3::new(
                    (self.origin_m[0] + i as f64 * self.cell_m) as f32,
                    (self.origin_m[1] + j as f64 * self.cell_m) as f32,
                    self.h(i, j),
                ));
            }
        }
        let idx = |i: usize, j: usize| (j * self.nx + i) as u32;
        for j in 0..self.ny - 1 {
            for i in 0..self.nx - 1 {
                m.triangles
                    .push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                m.triangles
                    .push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
        m.compute_smooth_normals();
        m
    }

    /// Lowest and highest heights.
    pub fn height_range(&self) -> (f32, f32) {
        self.heights_m
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), h| {
                (lo.min(*h), hi.max(*h))
            })
    }
}

/// A ground ready for a scene.
#[derive(Debug, Clone)]
pub struct Terrain {
    /// `scenes.sim.terrain`.
    pub label: String,
    /// `None` for a flat plane at z = 0.
    pub grid: Option<Arc<HeightGrid>>,
    /// Whether the regolith albedo is used (else the reference's plain brown).
    pub regolith: bool,
    /// Its render mesh.
    pub mesh: Arc<Mesh>,
}

impl Terrain {
    /// The flat plane z = 0.
    pub fn plane(regolith: bool) -> Terrain {
        Terrain {
            label: if regolith { "regolith_plane" } else { "plane" }.into(),
            grid: None,
            regolith,
            mesh: Arc::new(crate::raster::ground_quad(5.0)),
        }
    }

    fn from_grid(label: String, grid: HeightGrid) -> Terrain {
        let mesh = Arc::new(grid.mesh());
        Terrain {
            label,
            grid: Some(Arc::new(grid)),
            regolith: true,
            mesh,
        }
    }

    /// Ground height at world (x, y).
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        self.grid.as_ref().map_or(0.0, |g| g.height_at(x, y))
    }

    /// Lowest ground height.
    pub fn min_height(&self) -> f64 {
        self.grid
            .as_ref()
            .map_or(0.0, |g| f64::from(g.height_range().0))
    }
}

/// Loads the file-based grounds once (they are shared by all scenes); procedural grounds are
/// made per scene by [`make_terrain`].
#[derive(Debug, Clone)]
pub enum TerrainSource {
    Fixed(Terrain),
    Procedural(GroundSpec),
}

impl TerrainSource {
    /// `base_dir` resolves relative paths.
    pub fn load(spec: &GroundSpec, base_dir: &Path) -> Result<TerrainSource, TerrainError> {
        let resolve = |p: &Path| {
            if p.is_absolute() {
                p.to_owned()
            } else {
                base_dir.join(p)
            }
        };
        Ok(match spec {
            GroundSpec::Plane => TerrainSource::Fixed(Terrain::plane(false)),
            GroundSpec::Regolith => TerrainSource::Fixed(Terrain::plane(true)),
            GroundSpec::Dem {
                path,
                metres_per_px,
                cell_m,
                vertical_scale,
                rim_m,
            } => {
                let full = resolve(path);
                let err = |message: String| TerrainError::Dem {
                    path: full.clone(),
                    message,
                };
                let bytes = std::fs::read(&full).map_err(|e| err(e.to_string()))?;
                grasp_io::npy::check_npy_sizes(&bytes).map_err(err)?;
                let arr: ndarray::Array2<f32> = ndarray_npy::ReadNpyExt::read_npy(bytes.as_slice())
                    .map_err(|e: ndarray_npy::ReadNpyError| err(e.to_string()))?;
                let (ny, nx) = arr.dim();
                if nx < 2 || ny < 2 {
                    return Err(err(format!("grid {ny}×{nx} is smaller than 2×2")));
                }
                if let Some(bad) = arr.iter().position(|h| !h.is_finite()) {
                    return Err(err(format!("sample {bad} is not finite")));
                }
                let k = (cell_m / metres_per_px * vertical_scale) as f32;
                let rows: Vec<f32> = arr.iter().map(|h| h * k).collect();
                let g = HeightGrid::from_rows_north_up(nx, ny, *cell_m, &rows);
                let mut g = g.with_mirrored_rim(rim_cells(*rim_m, *cell_m));
                g.centre_on_origin();
                TerrainSource::Fixed(Terrain::from_grid(spec.label(), g))
            }
            GroundSpec::Heightmap {
                path,
                cell_m,
                height_scale_m,
                rim_m,
            } => {
                let full = resolve(path);
                let (nx, ny, rows) =
                    read_heightmap_png(&full).map_err(|message| TerrainError::Heightmap {
                        path: full.clone(),
                        message,
                    })?;
                let rows: Vec<f32> = rows.iter().map(|v| v * *height_scale_m as f32).collect();
                let g = HeightGrid::from_rows_north_up(nx, ny, *cell_m, &rows);
                let mut g = g.with_mirrored_rim(rim_cells(*rim_m, *cell_m));
                g.centre_on_origin();
                TerrainSource::Fixed(Terrain::from_grid(spec.label(), g))
            }
            GroundSpec::Procedural { .. } => TerrainSource::Procedural(spec.clone()),
        })
    }

    /// The terrain of one scene (procedural ones drawn from `rng`).
    pub fn terrain(&self, rng: &mut impl Rng) -> Terrain {
        match self {
            TerrainSource::Fixed(t) => t.clone(),
            TerrainSource::Procedural(spec) => make_terrain(spec, rng),
        }
    }
}

/// Whole cells of a rim of `rim_m` (rounded up).
fn rim_cells(rim_m: f64, cell_m: f64) -> usize {
    (rim_m / cell_m - 1e-9).ceil().max(0.0) as usize
}

/// Values in [0, 1] of a grey PNG, rows top-down.
fn read_heightmap_png(path: &Path) -> Result<(usize, usize, Vec<f32>), String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| e.to_string())?;
    let mut buf = vec![0; reader.output_buffer_size().ok_or("image too large")?];
    let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let (w, h) = (info.width as usize, info.height as usize);
    if w < 2 || h < 2 {
        return Err(format!("{w}×{h} is smaller than 2×2"));
    }
    let ch = info.color_type.samples();
    let values: Vec<f32> = match info.bit_depth {
        png::BitDepth::Sixteen => buf[..w * h * ch * 2]
            .chunks_exact(2 * ch)
            .map(|c| f32::from(u16::from_be_bytes([c[0], c[1]])) / 65535.0)
            .collect(),
        png::BitDepth::Eight => buf[..w * h * ch]
            .chunks_exact(ch)
            .map(|c| f32::from(c[0]) / 255.0)
            .collect(),
        d => return Err(format!("bit depth {d:?} (expected 8 or 16)")),
    };
    Ok((w, h, values))
}

/// A procedural ground: fractal value noise plus craters with raised rims.
pub fn make_terrain(spec: &GroundSpec, rng: &mut impl Rng) -> Terrain {
    let GroundSpec::Procedural {
        size_m,
        cell_m,
        amplitude_m,
        octaves,
        craters,
        crater_radius_m,
    } = spec
    else {
        unreachable!("make_terrain needs a procedural spec")
    };
    let n = (size_m / cell_m).round() as usize + 1;
    // Random lattice values for each octave.
    let base_cells = 4usize;
    let mut heights = vec![0f32; n * n];
    let mut amp = 1.0f32;
    let mut total = 0.0f32;
    for o in 0..*octaves {
        let cells = base_cells << o;
        if cells > n * 2 {
            break;
        }
        let lattice: Vec<f32> = (0..(cells + 1) * (cells + 1))
            .map(|_| rng.random::<f32>())
            .collect();
        for j in 0..n {
            for i in 0..n {
                let x = i as f32 / (n - 1) as f32 * cells as f32;
                let y = j as f32 / (n - 1) as f32 * cells as f32;
                let (xi, yi) = ((x as usize).min(cells - 1), (y as usize).min(cells - 1));
                let (fx, fy) = (x - xi as f32, y - yi as f32);
                let s = |v: f32| v * v * (3.0 - 2.0 * v);
                let (sx, sy) = (s(fx), s(fy));
                let l = |a: usize, b: usize| lattice[b * (cells + 1) + a];
                let a = l(xi, yi) * (1.0 - sx) + l(xi + 1, yi) * sx;
                let b = l(xi, yi + 1) * (1.0 - sx) + l(xi + 1, yi + 1) * sx;
                heights[j * n + i] += amp * (a * (1.0 - sy) + b * sy - 0.5);
            }
        }
        total += amp;
        amp *= 0.5;
    }
    let scale = (*amplitude_m as f32) / total.max(1e-6);
    for h in &mut heights {
        *h *= scale;
    }
    let half = (n - 1) as f64 * cell_m / 2.0;
    for _ in 0..*craters {
        let r = rng.random_range(crater_radius_m[0]..=crater_radius_m[1]);
        let c = Vec2::new(
            rng.random_range(-half..half) as f32,
            rng.random_range(-half..half) as f32,
        );
        let depth = (0.18 * r) as f32;
        let rim = (0.05 * r) as f32;
        let r = r as f32;
        for j in 0..n {
            for i in 0..n {
                let p = Vec2::new(
                    (-half + i as f64 * cell_m) as f32,
                    (-half + j as f64 * cell_m) as f32,
                );
                let d = (p - c).length() / r;
                let dh = if d < 1.0 {
                    depth * (d * d - 1.0) + rim
                } else {
                    rim * (-((d - 1.0) / 0.35).powi(2)).exp()
                };
                heights[j * n + i] += dh;
            }
        }
    }
    let mut g = HeightGrid {
        nx: n,
        ny: n,
        cell_m: *cell_m,
        origin_m: [-half, -half],
        heights_m: heights,
    };
    g.centre_on_origin();
    Terrain::from_grid(spec.label(), g)
}

/// Scattered rocks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RockSpec {
    /// Rocks per scene (default 8).
    #[serde(default = "default_rock_count")]
    pub count: u32,
    /// Radius range of a rock's longest axis, metres (default [0.004, 0.025]).
    #[serde(default = "default_rock_radius")]
    pub radius_m: [f64; 2],
    /// Fraction of a rock's height buried in the ground (default 0.3).
    #[serde(default = "default_embed")]
    pub embed: f64,
    /// Half-size of the square they are scattered over, around the view centre, metres
    /// (default 0.25).
    #[serde(default = "default_scatter")]
    pub scatter_half_m: f64,
}

fn default_rock_count() -> u32 {
    8
}
fn default_rock_radius() -> [f64; 2] {
    [0.004, 0.025]
}
fn default_embed() -> f64 {
    0.3
}
fn default_scatter() -> f64 {
    0.25
}

impl Default for RockSpec {
    fn default() -> Self {
        RockSpec {
            count: default_rock_count(),
            radius_m: default_rock_radius(),
            embed: default_embed(),
            scatter_half_m: default_scatter(),
        }
    }
}

impl RockSpec {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.radius_m[0] > 0.0 && self.radius_m[0] <= self.radius_m[1]) {
            return Err("rocks.radius_m must be [min, max] with 0 < min ≤ max".into());
        }
        if !(0.0..0.9).contains(&self.embed) {
            return Err("rocks.embed must be in [0, 0.9)".into());
        }
        if self.count > 500 {
            return Err("rocks.count must be at most 500".into());
        }
        Ok(())
    }
}

/// One rock: a convex hull in its local frame, and where it sits.
#[derive(Debug, Clone)]
pub struct Rock {
    /// Hull vertices (local frame).
    pub points: Vec<Vec3>,
    /// Flat-shaded render mesh of the hull.
    pub mesh: Arc<Mesh>,
    pub position_m: Vec3,
    /// Rotation about world z, radians.
    pub yaw_rad: f32,
    /// Linear albedo.
    pub albedo: Vec3,
}

/// Draws rocks on `terrain`.
pub fn make_rocks(spec: &RockSpec, terrain: &Terrain, rng: &mut impl Rng) -> Vec<Rock> {
    (0..spec.count)
        .map(|_| {
            let r = rng.random_range(spec.radius_m[0]..=spec.radius_m[1]) as f32;
            let axes = Vec3::new(
                r,
                r * rng.random_range(0.55f32..1.0),
                r * rng.random_range(0.35f32..0.75),
            );
            let pts: Vec<Vec3> = (0..28)
                .map(|_| {
                    // A random direction (normalised Gaussian-free: rejection in the cube).
                    let d = loop {
                        let v = Vec3::new(
                            rng.random_range(-1.0f32..1.0),
                            rng.random_range(-1.0f32..1.0),
                            rng.random_range(-1.0f32..1.0),
                        );
                        let l = v.length();
                        if l > 0.1 && l <= 1.0 {
                            break v / l;
                        }
                    };
                    d * axes * rng.random_range(0.75f32..1.0)
                })
                .collect();
            let (verts, tris) = rapier3d::parry::transformation::convex_hull(&pts);
            let mesh = Mesh {
                positions: verts.clone(),
                normals: Vec::new(),
                uvs: Vec::new(),
                triangles: tris,
            };
            let x = rng.random_range(-spec.scatter_half_m..spec.scatter_half_m);
            let y = rng.random_range(-spec.scatter_half_m..spec.scatter_half_m);
            let zmin = verts.iter().map(|v| v.z).fold(f32::INFINITY, f32::min);
            let zmax = verts.iter().map(|v| v.z).fold(f32::NEG_INFINITY, f32::max);
            let ground = terrain.height_at(x, y) as f32;
            let z = ground - zmin - (zmax - zmin) * spec.embed as f32;
            let tone = rng.random_range(0.55f32..1.0);
            Rock {
                points: verts,
                mesh: Arc::new(mesh),
                position_m: Vec3::new(x as f32, y as f32, z),
                yaw_rad: rng.random_range(0.0..std::f32::consts::TAU),
                albedo: Vec3::new(0.16, 0.10, 0.075) * tone,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn grid_height_matches_its_mesh() {
        let spec = GroundSpec::Procedural {
            size_m: 0.4,
            cell_m: 0.02,
            amplitude_m: 0.05,
            octaves: 3,
            craters: 2,
            crater_radius_m: [0.05, 0.1],
        };
        let t = make_terrain(&spec, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        let g = t.grid.as_ref().unwrap();
        assert!(t.height_at(0.0, 0.0).abs() < 1e-6);
        // Every vertex of the mesh lies on height_at.
        for p in &t.mesh.positions {
            let h = g.height_at(f64::from(p.x), f64::from(p.y));
            assert!((h - f64::from(p.z)).abs() < 1e-5);
        }
        // The middle of a diagonal edge too.
        let (x, y) = (
            g.origin_m[0] + 0.5 * g.cell_m,
            g.origin_m[1] + 0.5 * g.cell_m,
        );
        let want = (g.h(0, 0) + g.h(1, 1)) as f64 / 2.0;
        assert!((g.height_at(x, y) - want).abs() < 1e-6);
    }

    fn small_grid(nx: usize, ny: usize, heights: &[f32]) -> HeightGrid {
        HeightGrid::from_rows_north_up(nx, ny, 0.01, heights)
    }

    #[test]
    fn a_mirrored_rim_reflects_the_edges_and_keeps_the_grid_in_place() {
        // 3 × 2, rows north-up: north row 3 4 5, south row 0 1 2.
        let g = small_grid(3, 2, &[3.0, 4.0, 5.0, 0.0, 1.0, 2.0]);
        let r = g.with_mirrored_rim(2);
        assert_eq!((r.nx, r.ny), (7, 6));
        // Vertex (i, j) of the old grid is vertex (i + 2, j + 2) of the new, at the same place.
        for j in 0..2 {
            for i in 0..3 {
                assert_eq!(r.h(i + 2, j + 2), g.h(i, j));
            }
        }
        assert!((r.origin_m[0] - (g.origin_m[0] - 0.02)).abs() < 1e-12);
        // West of column 0: columns 1, 2 mirrored; south of row 0: rows 1, then 0 again
        // (a 2-row grid tiles 0 1 0 1 …).
        let south_row: Vec<f32> = (0..7).map(|i| r.h(i, 2)).collect();
        assert_eq!(south_row, vec![2.0, 1.0, 0.0, 1.0, 2.0, 1.0, 0.0]);
        let west_col: Vec<f32> = (0..6).map(|j| r.h(2, j)).collect();
        assert_eq!(west_col, vec![0.0, 3.0, 0.0, 3.0, 0.0, 3.0]);
        assert_eq!(g.with_mirrored_rim(0), g);
    }

    proptest::proptest! {
        /// Inside the old extent the surface is unchanged; a vertex k cells outside an edge
        /// has the height of the vertex k cells inside it (between vertices the rim's cells
        /// are split along their own diagonal, so only the vertices mirror exactly).
        #[test]
        fn the_rim_is_the_mirror_of_the_grid(
            heights in proptest::collection::vec(-0.05f32..0.05, 20),
            fx in 0.0f64..1.0, fy in 0.0f64..1.0, k in 0usize..4, m in 0usize..4,
        ) {
            let g = small_grid(5, 4, &heights);
            let r = g.with_mirrored_rim(3);
            let [x0, y0, x1, y1] = g.extent();
            let (x, y) = (x0 + fx * (x1 - x0), y0 + fy * (y1 - y0));
            proptest::prop_assert!((r.height_at(x, y) - g.height_at(x, y)).abs() < 1e-6);
            let (d, yv) = (k as f64 * 0.01, y0 + m as f64 * 0.01);
            for (outside, inside) in [
                (r.height_at(x1 + d, yv), g.height_at(x1 - d, yv)),
                (r.height_at(x0 - d, yv), g.height_at(x0 + d, yv)),
            ] {
                proptest::prop_assert!((outside - inside).abs() < 1e-6, "{} vs {}", outside, inside);
            }
        }
    }
}
