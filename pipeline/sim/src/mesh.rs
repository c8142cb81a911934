//! Mesh files (OBJ, STL), their validation, procedural tubes and rocks, and OBJ writing.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::math::{Vec2, Vec3};
use crate::raster::{Mesh, Texture};

/// Why a mesh cannot be used. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("cannot read mesh {path}: {message}")]
    Unreadable { path: PathBuf, message: String },
    #[error("mesh {path} has an unsupported extension (expected .obj or .stl)")]
    Format { path: PathBuf },
    #[error("mesh {path} has no triangles")]
    Empty { path: PathBuf },
    #[error("mesh {path}: vertex {vertex} is not finite (NaN or infinite)")]
    NonFinite { path: PathBuf, vertex: usize },
    #[error("mesh {path}: triangle {triangle} refers to a missing vertex")]
    BadIndex { path: PathBuf, triangle: usize },
    #[error("mesh {path} is non-manifold: {edges} edge(s) are shared by more than two triangles")]
    NonManifold { path: PathBuf, edges: usize },
    #[error("mesh {path} encloses no volume (flat or degenerate)")]
    NoVolume { path: PathBuf },
    #[error("cannot read texture {path}: {message}")]
    Texture { path: PathBuf, message: String },
    /// The io error is written into the message (and not returned from `source()`): a
    /// skipped mesh is reported by its message alone.
    #[error("cannot write {path}: {}", grasp_schema::error::foreign(error))]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
}

/// A mesh read from a file, with its material.
#[derive(Debug, Clone)]
pub struct LoadedMesh {
    pub mesh: Mesh,
    /// The diffuse texture the material names, resolved against the mesh's folder.
    pub texture_path: Option<PathBuf>,
    /// The material's diffuse colour (linear), if it has one.
    pub diffuse: Option<Vec3>,
}

/// What validation found beyond the errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MeshReport {
    pub vertices: usize,
    pub triangles: usize,
    /// Edges used by a single triangle (0 for a closed surface).
    pub open_edges: usize,
}

impl MeshReport {
    pub fn closed(&self) -> bool {
        self.open_edges == 0
    }
}

/// Reads an OBJ or STL file (by extension, any case).
pub fn load_mesh(path: &Path) -> Result<LoadedMesh, MeshError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("obj") => load_obj(path),
        Some("stl") => load_stl(path),
        _ => Err(MeshError::Format {
            path: path.to_owned(),
        }),
    }
}

fn load_obj(path: &Path) -> Result<LoadedMesh, MeshError> {
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let unreadable = |e: tobj::LoadError| MeshError::Unreadable {
        path: path.to_owned(),
        message: e.to_string(),
    };
    // tobj::load_obj, with our own MTL loader (see `load_mtl`).
    let file =
        std::fs::File::open(path).map_err(|_| unreadable(tobj::LoadError::OpenFileFailed))?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let (models, materials) =
        tobj::load_obj_buf(&mut std::io::BufReader::new(file), &options, |mtl| {
            load_mtl(&dir.join(mtl))
        })
        .map_err(unreadable)?;
    let materials = materials.unwrap_or_default();
    let mut mesh = Mesh::default();
    let mut material_id = None;
    let mut all_have_normals = true;
    let mut all_have_uvs = true;
    for m in &models {
        let mm = &m.mesh;
        let base = mesh.positions.len() as u32;
        let nv = mm.positions.len() / 3;
        mesh.positions.extend(
            mm.positions
                .chunks_exact(3)
                .map(|c| Vec3::new(c[0], c[1], c[2])),
        );
        if mm.normals.len() == nv * 3 && all_have_normals {
            mesh.normals.extend(
                mm.normals
                    .chunks_exact(3)
                    .map(|c| Vec3::new(c[0], c[1], c[2]).normalize_or(Vec3::Z)),
            );
        } else {
            all_have_normals = false;
        }
        if mm.texcoords.len() == nv * 2 && all_have_uvs {
            mesh.uvs
                .extend(mm.texcoords.chunks_exact(2).map(|c| Vec2::new(c[0], c[1])));
        } else {
            all_have_uvs = false;
        }
        mesh.triangles.extend(
            mm.indices
                .chunks_exact(3)
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
        material_id = material_id.or(mm.material_id);
    }
    if !all_have_normals {
        mesh.normals.clear();
    }
    if !all_have_uvs {
        mesh.uvs.clear();
    }
    let material = material_id.and_then(|i| materials.get(i));
    let dir = path.parent().unwrap_or(Path::new("."));
    let texture_path = material
        .and_then(|m| m.diffuse_texture.as_ref())
        .map(|t| dir.join(t.trim()))
        .filter(|_| !mesh.uvs.is_empty());
    let diffuse = material
        .and_then(|m| m.diffuse)
        .map(|d| Vec3::new(d[0], d[1], d[2]));
    Ok(LoadedMesh {
        mesh,
        texture_path,
        diffuse,
    })
}

/// Reads an MTL file for tobj. tobj 4.0.5 panics on a colour line (`Ka`, `Kd`, `Ks`, `Ke`)
/// with fewer than three values (`parse_float3` unwraps), so such a file is refused here
/// first, as tobj refuses other malformed lines. A material that does not load leaves the
/// mesh untextured (see `load_obj`).
fn load_mtl(path: &Path) -> tobj::MTLLoadResult {
    let text = std::fs::read(path).map_err(|_| tobj::LoadError::OpenFileFailed)?;
    for line in text.split(|&b| b == b'\n') {
        let line = String::from_utf8_lossy(line);
        let mut words = line.split_whitespace();
        if matches!(words.next(), Some("Ka" | "Kd" | "Ks" | "Ke")) && words.count() < 3 {
            return Err(tobj::LoadError::MaterialParseError);
        }
    }
    tobj::load_mtl_buf(&mut text.as_slice())
}

fn load_stl(path: &Path) -> Result<LoadedMesh, MeshError> {
    let unreadable = |message: String| MeshError::Unreadable {
        path: path.to_owned(),
        message,
    };
    let mut file = std::fs::File::open(path).map_err(|e| unreadable(e.to_string()))?;
    let stl = stl_io::read_stl(&mut file).map_err(|e| unreadable(e.to_string()))?;
    let mesh = Mesh {
        positions: stl
            .vertices
            .iter()
            .map(|v| Vec3::new(v[0], v[1], v[2]))
            .collect(),
        normals: Vec::new(),
        uvs: Vec::new(),
        triangles: stl
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u32))
            .collect(),
    };
    Ok(LoadedMesh {
        mesh,
        texture_path: None,
        diffuse: None,
    })
}

/// Checks a mesh: triangles present, finite vertices, valid indices, manifold edges (vertices
/// welded by position first, as texture seams split them), and a non-zero enclosed volume
/// when closed.
pub fn validate(mesh: &Mesh, path: &Path) -> Result<MeshReport, MeshError> {
    let path = || path.to_owned();
    if mesh.triangles.is_empty() {
        return Err(MeshError::Empty { path: path() });
    }
    if let Some(vertex) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(MeshError::NonFinite {
            path: path(),
            vertex,
        });
    }
    let n = mesh.positions.len() as u32;
    if let Some(triangle) = mesh
        .triangles
        .iter()
        .position(|t| t.iter().any(|&i| i >= n))
    {
        return Err(MeshError::BadIndex {
            path: path(),
            triangle,
        });
    }
    let (welded, tris) = weld(mesh);
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &tris {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
    }
    let non_manifold = edges.values().filter(|&&c| c > 2).count();
    if non_manifold > 0 {
        return Err(MeshError::NonManifold {
            path: path(),
            edges: non_manifold,
        });
    }
    let open_edges = edges.values().filter(|&&c| c == 1).count();
    let (lo, hi) = mesh.bounds();
    let extent = (hi - lo).max_element();
    if extent <= 0.0 {
        return Err(MeshError::NoVolume { path: path() });
    }
    if open_edges == 0 && signed_volume(&welded, &tris).abs() < 1e-9 * f64::from(extent).powi(3) {
        return Err(MeshError::NoVolume { path: path() });
    }
    Ok(MeshReport {
        vertices: welded.len(),
        triangles: mesh.triangles.len(),
        open_edges,
    })
}

/// Merges vertices with bit-identical positions; returns the unique positions and the
/// re-indexed non-degenerate triangles.
pub fn weld(mesh: &Mesh) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut map: HashMap<[u32; 3], u32> = HashMap::new();
    let mut unique = Vec::new();
    let remap: Vec<u32> = mesh
        .positions
        .iter()
        .map(|p| {
            let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
            *map.entry(key).or_insert_with(|| {
                unique.push(*p);
                (unique.len() - 1) as u32
            })
        })
        .collect();
    let tris = mesh
        .triangles
        .iter()
        .map(|t| t.map(|i| remap[i as usize]))
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    (unique, tris)
}

/// Signed volume enclosed by a triangle surface (positive when counter-clockwise outward).
pub fn signed_volume(positions: &[Vec3], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| positions[i as usize].as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// Reads a PNG texture (8- or 16-bit, grey or RGB(A)) as 8-bit RGB.
pub fn load_texture(path: &Path) -> Result<Texture, MeshError> {
    let err = |message: String| MeshError::Texture {
        path: path.to_owned(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| err(e.to_string()))?;
    let mut buf = vec![
        0;
        reader
            .output_buffer_size()
            .ok_or_else(|| err("too large".into()))?
    ];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| err(e.to_string()))?;
    let (w, h) = (info.width, info.height);
    let px = w as usize * h as usize;
    let channels = info.color_type.samples();
    let data = &buf[..px * channels];
    let rgb: Vec<u8> = match channels {
        1 => data.iter().flat_map(|&g| [g, g, g]).collect(),
        2 => data
            .chunks_exact(2)
            .flat_map(|c| [c[0], c[0], c[0]])
            .collect(),
        3 => data.to_vec(),
        4 => data
            .chunks_exact(4)
            .flat_map(|c| [c[0], c[1], c[2]])
            .collect(),
        _ => return Err(err(format!("{channels} channels"))),
    };
    Ok(Texture::from_rgb8(w, h, &rgb))
}

/// Writes a texture as an 8-bit RGB PNG.
pub fn write_texture(texture: &Texture, path: &Path) -> Result<(), MeshError> {
    let rgb: Vec<u8> = texture.texels.iter().flatten().copied().collect();
    let bytes = crate::encode::png_rgb(texture.width, texture.height, &rgb);
    std::fs::write(path, bytes).map_err(|source| MeshError::Write {
        path: path.to_owned(),
        error: source,
    })
}

/// Writes a mesh as Wavefront OBJ (with texture coordinates and normals when it has them);
/// with `material`, also `name.mtl` beside it naming the diffuse texture file.
pub fn write_obj(
    mesh: &Mesh,
    path: &Path,
    material: Option<(&str, Vec3)>,
) -> Result<(), MeshError> {
    let mut s = String::new();
    let _ = writeln!(s, "# written by grasp-sim");
    if let Some((texture_file, kd)) = material {
        let mtl = path.with_extension("mtl");
        let mtl_name = mtl
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("visual.mtl");
        let _ = writeln!(s, "mtllib {mtl_name}\nusemtl visual");
        let mut m = String::new();
        let _ = writeln!(m, "newmtl visual\nKd {} {} {}", kd.x, kd.y, kd.z);
        if !texture_file.is_empty() {
            let _ = writeln!(m, "map_Kd {texture_file}");
        }
        std::fs::write(&mtl, m).map_err(|source| MeshError::Write {
            path: mtl,
            error: source,
        })?;
    }
    for p in &mesh.positions {
        let _ = writeln!(s, "v {} {} {}", p.x, p.y, p.z);
    }
    for t in &mesh.uvs {
        let _ = writeln!(s, "vt {} {}", t.x, t.y);
    }
    for n in &mesh.normals {
        let _ = writeln!(s, "vn {} {} {}", n.x, n.y, n.z);
    }
    let (has_uv, has_n) = (!mesh.uvs.is_empty(), !mesh.normals.is_empty());
    for t in &mesh.triangles {
        let _ = write!(s, "f");
        for &i in t {
            let i = i + 1;
            let _ = match (has_uv, has_n) {
                (true, true) => write!(s, " {i}/{i}/{i}"),
                (true, false) => write!(s, " {i}/{i}"),
                (false, true) => write!(s, " {i}//{i}"),
                (false, false) => write!(s, " {i}"),
            };
        }
        s.push('\n');
    }
    std::fs::write(path, s).map_err(|source| MeshError::Write {
        path: path.to_owned(),
        error: source,
    })
}

/// How the ends of a hollow tube are closed.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TubeCaps {
    /// Both ends closed.
    #[default]
    Both,
    /// The −z end closed, the +z end open (a sample tube without its lid).
    One,
    /// Both ends open (a pipe).
    None,
}

/// A tube along local z, centred on the origin: outer radius `radius_m`, length `length_m`;
/// solid when `wall_m` is `None`, else hollow with that wall and `caps`. Side normals are smooth;
/// ends are flat. Counter-clockwise triangles face outwards (into the wall for inner faces).
pub fn tube_mesh(
    length_m: f32,
    radius_m: f32,
    wall_m: Option<f32>,
    caps: TubeCaps,
    segments: u32,
) -> Mesh {
    let n = segments.max(3);
    let h = length_m / 2.0;
    let mut m = Mesh::default();
    let ring = |m: &mut Mesh, r: f32, z: f32, outward: f32| -> u32 {
        let base = m.positions.len() as u32;
        for i in 0..n {
            let a = std::f32::consts::TAU * i as f32 / n as f32;
            let (s, c) = a.sin_cos();
            m.positions.push(Vec3::new(r * c, r * s, z));
            m.normals.push(Vec3::new(c, s, 0.0) * outward);
        }
        base
    };
    // Side between two rings (same radius), facing `outward` (+1 out, −1 in).
    let side = |m: &mut Mesh, r: f32, z0: f32, z1: f32, outward: f32| {
        let b = ring(m, r, z0, outward);
        let t = ring(m, r, z1, outward);
        for i in 0..n {
            let j = (i + 1) % n;
            if outward > 0.0 {
                m.triangles.push([b + i, b + j, t + j]);
                m.triangles.push([b + i, t + j, t + i]);
            } else {
                m.triangles.push([b + i, t + j, b + j]);
                m.triangles.push([b + i, t + i, t + j]);
            }
        }
    };
    // A flat disc (r_in = 0) or annulus at z facing `up` (+1: +z, −1: −z).
    let disc = |m: &mut Mesh, r_in: f32, r_out: f32, z: f32, up: f32| {
        let normal = Vec3::new(0.0, 0.0, up);
        let o = ring(m, r_out, z, 1.0);
        for k in 0..n {
            m.normals[(o + k) as usize] = normal;
        }
        if r_in <= 0.0 {
            let c = m.positions.len() as u32;
            m.positions.push(Vec3::new(0.0, 0.0, z));
            m.normals.push(normal);
            for i in 0..n {
                let j = (i + 1) % n;
                if up > 0.0 {
                    m.triangles.push([c, o + i, o + j]);
                } else {
                    m.triangles.push([c, o + j, o + i]);
                }
            }
        } else {
            let inner = ring(m, r_in, z, 1.0);
            for k in 0..n {
                m.normals[(inner + k) as usize] = normal;
            }
            for i in 0..n {
                let j = (i + 1) % n;
                if up > 0.0 {
                    m.triangles.push([inner + i, o + i, o + j]);
                    m.triangles.push([inner + i, o + j, inner + j]);
                } else {
                    m.triangles.push([inner + i, o + j, o + i]);
                    m.triangles.push([inner + i, inner + j, o + j]);
                }
            }
        }
    };
    match wall_m.filter(|w| *w > 0.0 && *w < radius_m) {
        None => {
            side(&mut m, radius_m, -h, h, 1.0);
            disc(&mut m, 0.0, radius_m, -h, -1.0);
            disc(&mut m, 0.0, radius_m, h, 1.0);
        }
        Some(w) => {
            let ri = radius_m - w;
            let (bottom_closed, top_closed) = match caps {
                TubeCaps::Both => (true, true),
                TubeCaps::One => (true, false),
                TubeCaps::None => (false, false),
            };
            let zb = if bottom_closed { -h + w } else { -h };
            let zt = if top_closed { h - w } else { h };
            side(&mut m, radius_m, -h, h, 1.0);
            side(&mut m, ri, zb, zt, -1.0);
            if bottom_closed {
                disc(&mut m, 0.0, radius_m, -h, -1.0);
                disc(&mut m, 0.0, ri, zb, 1.0);
            } else {
                disc(&mut m, ri, radius_m, -h, -1.0);
            }
            if top_closed {
                disc(&mut m, 0.0, radius_m, h, 1.0);
                disc(&mut m, 0.0, ri, zt, -1.0);
            } else {
                disc(&mut m, ri, radius_m, h, 1.0);
            }
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tube_volumes_match_the_formulas() {
        let (l, r) = (0.12f32, 0.01f32);
        let pi = std::f64::consts::PI;
        let n = 256;
        // A regular n-gon has area n/2·r²·sin(2π/n).
        let poly = |r: f64| f64::from(n) / 2.0 * r * r * (2.0 * pi / f64::from(n)).sin();
        let solid = tube_mesh(l, r, None, TubeCaps::Both, n);
        let rep = validate(&solid, Path::new("solid")).unwrap();
        assert!(rep.closed());
        let (p, t) = weld(&solid);
        let v = signed_volume(&p, &t);
        assert!((v - poly(0.01) * 0.12).abs() < 1e-9, "{v}");
        for caps in [TubeCaps::Both, TubeCaps::One, TubeCaps::None] {
            let w = 0.002f32;
            let hollow = tube_mesh(l, r, Some(w), caps, n);
            let rep = validate(&hollow, Path::new("hollow")).unwrap();
            assert!(rep.closed(), "{caps:?}: {} open edges", rep.open_edges);
            let (p, t) = weld(&hollow);
            let v = signed_volume(&p, &t);
            let ends = match caps {
                TubeCaps::Both => 2.0,
                TubeCaps::One => 1.0,
                TubeCaps::None => 0.0,
            };
            let want = poly(0.01) * 0.12 - poly(0.008) * (0.12 - ends * 0.002);
            assert!((v - want).abs() < 1e-8, "{caps:?}: {v} vs {want}");
        }
    }

    #[test]
    fn bad_meshes_are_named() {
        let p = Path::new("/x/bad.obj");
        let empty = Mesh::default();
        assert!(
            validate(&empty, p)
                .unwrap_err()
                .to_string()
                .contains("/x/bad.obj")
        );
        let mut nan = tube_mesh(0.1, 0.01, None, TubeCaps::Both, 8);
        nan.positions[3].y = f32::NAN;
        assert!(matches!(
            validate(&nan, p),
            Err(MeshError::NonFinite { vertex: 3, .. })
        ));
        // Three triangles on one edge.
        let fan = Mesh {
            positions: vec![
                Vec3::ZERO,
                Vec3::X,
                Vec3::Y,
                Vec3::Z,
                Vec3::new(0.5, -1.0, 0.3),
            ],
            triangles: vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
            ..Mesh::default()
        };
        assert!(matches!(
            validate(&fan, p),
            Err(MeshError::NonManifold { edges: 1, .. })
        ));
        assert!(matches!(
            load_mesh(Path::new("/nonexistent/m.obj")),
            Err(MeshError::Unreadable { .. })
        ));
        assert!(matches!(
            load_mesh(Path::new("m.ply")),
            Err(MeshError::Format { .. })
        ));
    }

    /// The io reason is in the message once, and not again as a source.
    #[test]
    fn a_write_error_shows_its_reason_once() {
        let dir = tempfile::tempdir().unwrap();
        let e = write_texture(
            &Texture::from_rgb8(1, 1, &[0, 0, 0]),
            &dir.path().join("no/such/folder/t.png"),
        )
        .unwrap_err();
        let text = grasp_schema::error::chain(&e).to_string();
        assert_eq!(text, e.to_string());
        assert!(std::error::Error::source(&e).is_none());
        assert_eq!(text.matches("t.png").count(), 1, "{text}");
        assert_eq!(
            text.matches("No such file or directory").count(),
            1,
            "{text}"
        );
    }
}
