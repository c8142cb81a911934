//! Objects and their physics models: parametric sample tubes and converted mesh files
//! (scaled, V-HACD collision parts, mass and inertia from a density), written as URDF.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rapier3d::parry::mass_properties::MassProperties;
use rapier3d::parry::transformation::vhacd::{VHACD, VHACDParameters};
use serde::{Deserialize, Serialize};

use crate::camera::Intrinsics;
use crate::math::{Mat3, Vec3};
use crate::mesh::{self, MeshError, TubeCaps};
use crate::raster::{Mesh, Texture};

/// Largest texture side kept for rendering (scanned-object textures are 4096² and the object
/// covers a few hundred pixels).
pub const MAX_TEXTURE_PX: u32 = 1024;

/// Mass, centre of mass and inertia of a rigid body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MassProps {
    pub mass_kg: f64,
    /// Centre of mass in the object frame, metres.
    pub com_m: [f64; 3],
    /// Inertia tensor about the centre of mass, object axes, row-major, kg·m².
    pub inertia_kgm2: [f64; 9],
}

impl MassProps {
    fn from_parry(mp: &MassProperties) -> MassProps {
        let i = mp.reconstruct_inertia_matrix();
        let c = i.to_cols_array();
        // Symmetric, so column-major equals row-major.
        MassProps {
            mass_kg: f64::from(mp.mass()),
            com_m: mp.local_com.as_dvec3().to_array(),
            inertia_kgm2: c.map(f64::from),
        }
    }

    /// The parry/rapier form.
    pub fn to_parry(&self) -> MassProperties {
        let m = Mat3::from_cols_array(&self.inertia_kgm2.map(|v| v as f32));
        MassProperties::with_inertia_matrix(
            Vec3::from_array(self.com_m.map(|v| v as f32)),
            self.mass_kg as f32,
            m,
        )
    }
}

/// A convex collision part, object frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPart {
    pub points: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
}

/// Kind of object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    Tube,
    Mesh,
}

impl ObjectKind {
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Tube => "tube",
            ObjectKind::Mesh => "mesh",
        }
    }
}

/// An object ready for the world: visual mesh, collision parts and mass properties.
#[derive(Debug, Clone)]
pub struct ObjectModel {
    pub object_id: String,
    pub kind: ObjectKind,
    /// The source mesh file, or a description of the generator for tubes.
    pub source_path: String,
    /// Factor applied to the source mesh's coordinates.
    pub scale: f64,
    /// Visual mesh in the object frame (metres).
    pub visual: Arc<Mesh>,
    pub texture: Option<Arc<Texture>>,
    /// Linear albedo (tint of the texture when there is one).
    pub albedo: Vec3,
    pub parts: Vec<ConvexPart>,
    pub mass: MassProps,
    pub bbox_min_m: Vec3,
    pub bbox_max_m: Vec3,
}

impl ObjectModel {
    /// The radius of the smallest sphere about the object origin holding the visual mesh.
    pub fn bounding_radius_m(&self) -> f32 {
        self.visual
            .positions
            .iter()
            .map(|p| p.length())
            .fold(0.0, f32::max)
    }
}

/// One parametric tube, with resolved dimensions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TubeDims {
    pub length_m: f64,
    pub diameter_m: f64,
    /// Wall thickness; `None` = solid.
    pub wall_m: Option<f64>,
    pub caps: TubeCaps,
    /// Mass; `None` = from `density_kg_m3` and the volume.
    pub mass_kg: Option<f64>,
    pub density_kg_m3: f64,
    pub segments: u32,
}

impl Default for TubeDims {
    /// The reference system's tube: 0.12 m × r 0.01 m, closed, 0.05 kg, 32 segments.
    fn default() -> Self {
        TubeDims {
            length_m: 0.12,
            diameter_m: 0.02,
            wall_m: None,
            caps: TubeCaps::Both,
            mass_kg: Some(0.05),
            density_kg_m3: 1200.0,
            segments: 32,
        }
    }
}

/// Tube colour (linear), the reference's light grey 0.9 in sRGB.
pub const TUBE_ALBEDO: Vec3 = Vec3::new(0.79, 0.79, 0.79);

/// Builds a parametric tube: procedural mesh, one convex part (its hull), mass from the closed
/// mesh's volume.
pub fn tube_model(object_id: &str, dims: &TubeDims) -> ObjectModel {
    let mesh = mesh::tube_mesh(
        dims.length_m as f32,
        (dims.diameter_m / 2.0) as f32,
        dims.wall_m.map(|w| w as f32),
        dims.caps,
        dims.segments,
    );
    let (welded, tris) = mesh::weld(&mesh);
    let volume = mesh::signed_volume(&welded, &tris);
    let density = dims.mass_kg.map_or(dims.density_kg_m3, |m| m / volume);
    let mp = MassProperties::from_trimesh(density as f32, &welded, &tris);
    let hull = rapier3d::parry::transformation::convex_hull(&welded);
    let (lo, hi) = mesh.bounds();
    let source = format!(
        "tube:length_m={},diameter_m={},wall_m={},caps={:?}",
        dims.length_m,
        dims.diameter_m,
        dims.wall_m
            .map_or_else(|| "solid".into(), |w| w.to_string()),
        dims.caps
    );
    ObjectModel {
        object_id: object_id.into(),
        kind: ObjectKind::Tube,
        source_path: source,
        scale: 1.0,
        visual: Arc::new(mesh),
        texture: None,
        albedo: TUBE_ALBEDO,
        parts: vec![ConvexPart {
            points: hull.0,
            triangles: hull.1,
        }],
        mass: MassProps::from_parry(&mp),
        bbox_min_m: lo,
        bbox_max_m: hi,
    }
}

/// How a mesh is scaled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MeshScale {
    /// Multiply the file's coordinates (1 = the file is in metres).
    Factor(f64),
    /// Scale so the largest side of the bounding box is this long, metres.
    SizeM(f64),
    /// Scale so the largest side of the bounding box spans this fraction of the shorter side
    /// of the camera's ground footprint (from its field of view and height), as the reference
    /// system's converter did (the largest side, as a dropped object may lie along it).
    FitView(f64),
}

impl Default for MeshScale {
    fn default() -> Self {
        MeshScale::FitView(0.5)
    }
}

/// The camera a `fit_view` scale refers to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewFit {
    pub intrinsics: Intrinsics,
    pub height_m: f64,
}

impl ViewFit {
    /// The footprint's width and height per metre of camera height.
    fn footprint_per_m(&self) -> (f64, f64) {
        let k = &self.intrinsics;
        (f64::from(k.width_px) / k.fx, f64::from(k.height_px) / k.fy)
    }

    /// Shorter side of the ground footprint of a straight-down camera, metres.
    pub fn footprint_short_side_m(&self) -> f64 {
        let (w, h) = self.footprint_per_m();
        w.min(h) * self.height_m
    }

    /// Longer side of the ground footprint of a straight-down camera, metres.
    pub fn footprint_long_side_m(&self) -> f64 {
        let (w, h) = self.footprint_per_m();
        w.max(h) * self.height_m
    }
}

/// V-HACD settings (parry's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VhacdSpec {
    /// Voxel resolution along the longest axis (default 64).
    #[serde(default = "default_resolution")]
    pub resolution: u32,
    /// Concavity threshold, relative (default 0.01).
    #[serde(default = "default_concavity")]
    pub concavity: f64,
    /// Largest number of convex parts (default 16).
    #[serde(default = "default_max_hulls")]
    pub max_convex_hulls: u32,
}

fn default_resolution() -> u32 {
    64
}
fn default_concavity() -> f64 {
    0.01
}
fn default_max_hulls() -> u32 {
    16
}

impl Default for VhacdSpec {
    fn default() -> Self {
        VhacdSpec {
            resolution: default_resolution(),
            concavity: default_concavity(),
            max_convex_hulls: default_max_hulls(),
        }
    }
}

/// The options of one mesh conversion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshConvert {
    pub scale: MeshScale,
    pub view: ViewFit,
    /// Mass; `None` = from the density.
    pub mass_kg: Option<f64>,
    pub density_kg_m3: f64,
    pub vhacd: VhacdSpec,
}

/// The outcome of a mesh conversion.
#[derive(Debug, Clone)]
pub struct Converted {
    pub model: ObjectModel,
    /// Things worth telling (an open mesh, a missing texture).
    pub notes: Vec<String>,
}

/// Converts a mesh file: reads and validates it, scales it (re-centred on its bounding box),
/// decomposes it into convex parts with V-HACD, computes mass and inertia (from the closed
/// mesh, or from the parts when the mesh is open) and loads its texture.
pub fn convert_mesh(
    object_id: &str,
    path: &Path,
    opts: &MeshConvert,
) -> Result<Converted, MeshError> {
    let loaded = mesh::load_mesh(path)?;
    let report = mesh::validate(&loaded.mesh, path)?;
    let mut notes = Vec::new();
    let mut m = loaded.mesh;
    let (lo, hi) = m.bounds();
    let size = hi - lo;
    let scale = match opts.scale {
        MeshScale::Factor(f) => f,
        MeshScale::SizeM(s) => s / f64::from(size.max_element()),
        MeshScale::FitView(frac) => {
            frac * opts.view.footprint_short_side_m() / f64::from(size.max_element())
        }
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(MeshError::NoVolume {
            path: path.to_owned(),
        });
    }
    let centre = (lo + hi) * 0.5;
    for p in &mut m.positions {
        *p = (*p - centre) * scale as f32;
    }
    if m.normals.is_empty() {
        m.compute_smooth_normals();
    }
    let (welded, tris) = mesh::weld(&m);
    let params = VHACDParameters {
        resolution: opts.vhacd.resolution,
        concavity: opts.vhacd.concavity as f32,
        max_convex_hulls: opts.vhacd.max_convex_hulls,
        ..VHACDParameters::default()
    };
    let decomposition = VHACD::decompose(&params, &welded, &tris, false);
    let mut parts: Vec<ConvexPart> = decomposition
        .compute_convex_hulls(params.convex_hull_downsampling)
        .into_iter()
        .filter(|(p, t)| p.len() >= 4 && !t.is_empty())
        .map(|(points, triangles)| ConvexPart { points, triangles })
        .collect();
    if parts.is_empty() {
        // Too thin for the voxels: fall back to the hull of the whole mesh.
        let hull = rapier3d::parry::transformation::convex_hull(&welded);
        notes.push(format!(
            "{}: V-HACD found no part at resolution {}; using the convex hull",
            path.display(),
            opts.vhacd.resolution
        ));
        parts.push(ConvexPart {
            points: hull.0,
            triangles: hull.1,
        });
    }
    let closed_volume = if report.closed() {
        mesh::signed_volume(&welded, &tris)
    } else {
        0.0
    };
    let mp = if closed_volume > 0.0 {
        let density = opts
            .mass_kg
            .map_or(opts.density_kg_m3, |mk| mk / closed_volume);
        MassProperties::from_trimesh(density as f32, &welded, &tris)
    } else {
        notes.push(format!(
            "{} is not closed ({} open edges): mass and inertia come from its {} convex parts",
            path.display(),
            report.open_edges,
            parts.len()
        ));
        let unit: MassProperties = parts
            .iter()
            .map(|p| MassProperties::from_convex_polyhedron(1.0, &p.points, &p.triangles))
            .sum();
        let volume = f64::from(unit.mass());
        let density = opts.mass_kg.map_or(opts.density_kg_m3, |mk| mk / volume);
        parts
            .iter()
            .map(|p| {
                MassProperties::from_convex_polyhedron(density as f32, &p.points, &p.triangles)
            })
            .sum()
    };
    let texture = match &loaded.texture_path {
        Some(t) => match mesh::load_texture(t) {
            Ok(tex) => Some(Arc::new(tex.downsampled(MAX_TEXTURE_PX))),
            Err(e) => {
                notes.push(format!("{e}; drawing it untextured"));
                None
            }
        },
        None => None,
    };
    let albedo = if texture.is_some() {
        Vec3::ONE
    } else {
        loaded
            .diffuse
            .unwrap_or(Vec3::splat(0.6))
            .clamp(Vec3::ZERO, Vec3::ONE)
    };
    let (lo, hi) = m.bounds();
    Ok(Converted {
        model: ObjectModel {
            object_id: object_id.into(),
            kind: ObjectKind::Mesh,
            source_path: path.display().to_string(),
            scale,
            visual: Arc::new(m),
            texture,
            albedo,
            parts,
            mass: MassProps::from_parry(&mp),
            bbox_min_m: lo,
            bbox_max_m: hi,
        },
        notes,
    })
}

/// The files an object's URDF refers to.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfFiles {
    pub urdf: PathBuf,
    pub visual: PathBuf,
    pub collision: Vec<PathBuf>,
}

/// Writes `dir/model.urdf`, `dir/visual.obj` (+ `.mtl` and `texture.png`) and
/// `dir/collision_NN.obj`, one per convex part.
pub fn write_urdf(model: &ObjectModel, dir: &Path) -> Result<UrdfFiles, MeshError> {
    let werr = |path: &Path, source: std::io::Error| MeshError::Write {
        path: path.to_owned(),
        error: source,
    };
    std::fs::create_dir_all(dir).map_err(|e| werr(dir, e))?;
    let visual = dir.join("visual.obj");
    let tex_name = if let Some(t) = &model.texture {
        mesh::write_texture(t, &dir.join("texture.png"))?;
        "texture.png"
    } else {
        ""
    };
    mesh::write_obj(&model.visual, &visual, Some((tex_name, model.albedo)))?;
    let mut collision = Vec::new();
    for (k, part) in model.parts.iter().enumerate() {
        let p = dir.join(format!("collision_{k:02}.obj"));
        let m = Mesh {
            positions: part.points.clone(),
            triangles: part.triangles.clone(),
            ..Mesh::default()
        };
        mesh::write_obj(&m, &p, None)?;
        collision.push(p);
    }
    let i = &model.mass.inertia_kgm2;
    let zero = urdf_rs::Pose::default();
    let mesh_geom = |p: &Path| urdf_rs::Geometry::Mesh {
        filename: p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        scale: None,
    };
    let robot = urdf_rs::Robot {
        name: model.object_id.clone(),
        version: None,
        links: vec![urdf_rs::Link {
            name: "base_link".into(),
            inertial: urdf_rs::Inertial {
                origin: urdf_rs::Pose {
                    xyz: urdf_rs::Vec3(model.mass.com_m),
                    rpy: urdf_rs::Vec3([0.0; 3]),
                },
                mass: urdf_rs::Mass {
                    value: model.mass.mass_kg,
                },
                inertia: urdf_rs::Inertia {
                    ixx: i[0],
                    ixy: i[1],
                    ixz: i[2],
                    iyy: i[4],
                    iyz: i[5],
                    izz: i[8],
                },
            },
            visual: vec![urdf_rs::Visual {
                name: None,
                origin: zero.clone(),
                geometry: mesh_geom(&visual),
                material: Some(urdf_rs::Material {
                    name: "visual".into(),
                    color: Some(urdf_rs::Color {
                        rgba: urdf_rs::Vec4([
                            f64::from(model.albedo.x),
                            f64::from(model.albedo.y),
                            f64::from(model.albedo.z),
                            1.0,
                        ]),
                    }),
                    // The texture is named by visual.mtl (`map_Kd`), where every OBJ reader
                    // finds it; urdf-rs 0.10 cannot serialise a material's <texture>.
                    texture: None,
                }),
            }],
            collision: collision
                .iter()
                .enumerate()
                .map(|(k, p)| urdf_rs::Collision {
                    name: Some(format!("part_{k:02}")),
                    origin: zero.clone(),
                    geometry: mesh_geom(p),
                })
                .collect(),
        }],
        joints: Vec::new(),
        materials: Vec::new(),
    };
    let urdf = dir.join("model.urdf");
    let xml = urdf_rs::write_to_string(&robot)
        .map_err(|e| werr(&urdf, std::io::Error::other(e.to_string())))?;
    std::fs::write(&urdf, format!("<?xml version=\"1.0\"?>\n{xml}\n"))
        .map_err(|e| werr(&urdf, e))?;
    Ok(UrdfFiles {
        urdf,
        visual,
        collision,
    })
}

/// Reads an object back from a URDF written by [`write_urdf`] (or any single-link URDF with
/// mesh geometry): visual mesh and texture, collision meshes (each used as a convex part),
/// inertial.
pub fn read_urdf(
    object_id: &str,
    kind: ObjectKind,
    source_path: &str,
    scale: f64,
    urdf: &Path,
) -> Result<ObjectModel, MeshError> {
    let unreadable = |message: String| MeshError::Unreadable {
        path: urdf.to_owned(),
        message,
    };
    let robot = urdf_rs::read_file(urdf).map_err(|e| unreadable(e.to_string()))?;
    let link = robot
        .links
        .first()
        .ok_or_else(|| unreadable("no link".into()))?;
    let dir = urdf.parent().unwrap_or(Path::new("."));
    let mesh_path = |g: &urdf_rs::Geometry| -> Result<PathBuf, MeshError> {
        match g {
            urdf_rs::Geometry::Mesh { filename, .. } => Ok(dir.join(filename)),
            _ => Err(unreadable("only mesh geometry is supported".into())),
        }
    };
    let vis = link
        .visual
        .first()
        .ok_or_else(|| unreadable("no visual".into()))?;
    let vpath = mesh_path(&vis.geometry)?;
    let loaded = mesh::load_mesh(&vpath)?;
    let mut visual = loaded.mesh;
    if visual.normals.is_empty() {
        visual.compute_smooth_normals();
    }
    let texture = match &loaded.texture_path {
        Some(t) => Some(Arc::new(mesh::load_texture(t)?.downsampled(MAX_TEXTURE_PX))),
        None => None,
    };
    let albedo = if texture.is_some() {
        Vec3::ONE
    } else {
        loaded.diffuse.unwrap_or(Vec3::splat(0.6))
    };
    let mut parts = Vec::new();
    for c in &link.collision {
        let p = mesh_path(&c.geometry)?;
        let m = mesh::load_mesh(&p)?.mesh;
        let (pts, _) = mesh::weld(&m);
        let hull = rapier3d::parry::transformation::convex_hull(&pts);
        parts.push(ConvexPart {
            points: hull.0,
            triangles: hull.1,
        });
    }
    if parts.is_empty() {
        return Err(unreadable("no collision geometry".into()));
    }
    let inr = &link.inertial;
    let t = &inr.inertia;
    let (lo, hi) = visual.bounds();
    Ok(ObjectModel {
        object_id: object_id.into(),
        kind,
        source_path: source_path.into(),
        scale,
        visual: Arc::new(visual),
        texture,
        albedo,
        parts,
        mass: MassProps {
            mass_kg: inr.mass.value,
            com_m: inr.origin.xyz.0,
            inertia_kgm2: [
                t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
            ],
        },
        bbox_min_m: lo,
        bbox_max_m: hi,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_tube_has_the_reference_mass_and_cylinder_inertia() {
        let m = tube_model("t", &TubeDims::default());
        assert!((m.mass.mass_kg - 0.05).abs() < 1e-6);
        // Solid cylinder: Izz = m r²/2, Ixx = m (3r² + L²)/12 (32-gon: within 1 %).
        let (r, l, mass) = (0.01, 0.12, 0.05);
        let izz = mass * r * r / 2.0;
        let ixx = mass * (3.0 * r * r + l * l) / 12.0;
        let i = m.mass.inertia_kgm2;
        assert!((i[8] - izz).abs() / izz < 0.02, "{} vs {izz}", i[8]);
        assert!((i[0] - ixx).abs() / ixx < 0.01, "{} vs {ixx}", i[0]);
        assert!(m.mass.com_m.iter().all(|c| c.abs() < 1e-6));
        assert_eq!(m.parts.len(), 1);
    }

    #[test]
    fn hollow_one_capped_tube_has_its_centre_of_mass_towards_the_cap() {
        let dims = TubeDims {
            wall_m: Some(0.0015),
            caps: TubeCaps::One,
            mass_kg: None,
            ..TubeDims::default()
        };
        let m = tube_model("t", &dims);
        assert!(m.mass.com_m[2] < -0.001, "{:?}", m.mass.com_m);
        assert!(m.mass.mass_kg < 0.02);
    }

    #[test]
    fn urdf_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let m = tube_model("tube_0", &TubeDims::default());
        let files = write_urdf(&m, dir.path()).unwrap();
        let back = read_urdf("tube_0", ObjectKind::Tube, &m.source_path, 1.0, &files.urdf).unwrap();
        assert!((back.mass.mass_kg - m.mass.mass_kg).abs() < 1e-12);
        for k in 0..9 {
            assert!((back.mass.inertia_kgm2[k] - m.mass.inertia_kgm2[k]).abs() < 1e-12);
        }
        assert_eq!(back.visual.triangles.len(), m.visual.triangles.len());
        assert_eq!(back.parts.len(), 1);
        let xml = std::fs::read_to_string(&files.urdf).unwrap();
        assert!(
            xml.contains("collision_00.obj") && xml.contains("visual.obj"),
            "{xml}"
        );
    }
}
