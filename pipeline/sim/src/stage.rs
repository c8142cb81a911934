//! The `objects` and `simulate` stage kinds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use grasp_engine::{StageContext, StageError, StageKind};
use grasp_schema::{SceneRecord, Table};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::mesh::TubeCaps;
use crate::objects::{
    MeshConvert, MeshScale, ObjectModel, TubeDims, VhacdSpec, ViewFit, convert_mesh, tube_model,
    write_urdf,
};
use crate::objects_table::{OBJECTS, ObjectRecord, input_objects};
use crate::recipe::SceneRecipe;
use crate::scene::{IntrinsicsSpec, SceneSpec, generate_scene};
use crate::terrain::TerrainSource;

// ---------------------------------------------------------------------------------------------
// objects

/// A family of parametric sample tubes; each dimension is drawn uniformly from its range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TubeSet {
    /// How many tubes (default 1).
    #[serde(default = "one_u32")]
    pub count: u32,
    /// Length range, metres (default [0.12, 0.12], the reference's).
    #[serde(default = "default_length")]
    pub length_m: [f64; 2],
    /// Outer diameter range, metres (default [0.02, 0.02]).
    #[serde(default = "default_diameter")]
    pub diameter_m: [f64; 2],
    /// Wall thickness range, metres; `null` (default) for solid tubes.
    #[serde(default)]
    pub wall_m: Option<[f64; 2]>,
    /// Closed ends of hollow tubes: `both` (default), `one`, `none`.
    #[serde(default)]
    pub caps: TubeCaps,
    /// Mass of every tube, kg (default 0.05, the reference's); `null` for density × volume.
    #[serde(default = "default_tube_mass")]
    pub mass_kg: Option<f64>,
    /// Density when `mass_kg` is null, kg/m³ (default 1200).
    #[serde(default = "default_tube_density")]
    pub density_kg_m3: f64,
    /// Segments around (default 32, the reference's mesh).
    #[serde(default = "default_segments")]
    pub segments: u32,
}

fn one_u32() -> u32 {
    1
}
fn default_length() -> [f64; 2] {
    [0.12, 0.12]
}
fn default_diameter() -> [f64; 2] {
    [0.02, 0.02]
}
#[allow(clippy::unnecessary_wraps)] // A serde default for an optional field.
fn default_tube_mass() -> Option<f64> {
    Some(0.05)
}
fn default_tube_density() -> f64 {
    1200.0
}
fn default_segments() -> u32 {
    32
}

impl Default for TubeSet {
    fn default() -> Self {
        TubeSet {
            count: 1,
            length_m: default_length(),
            diameter_m: default_diameter(),
            wall_m: None,
            caps: TubeCaps::Both,
            mass_kg: default_tube_mass(),
            density_kg_m3: default_tube_density(),
            segments: default_segments(),
        }
    }
}

impl TubeSet {
    fn validate(&self) -> Result<(), String> {
        let range = |name: &str, r: [f64; 2]| {
            if r[0] > 0.0 && r[0] <= r[1] && r[1].is_finite() {
                Ok(())
            } else {
                Err(format!(
                    "tubes.{name} must be [min, max] with 0 < min ≤ max"
                ))
            }
        };
        range("length_m", self.length_m)?;
        range("diameter_m", self.diameter_m)?;
        if let Some(w) = self.wall_m {
            range("wall_m", w)?;
            if w[1] * 2.0 >= self.diameter_m[0] {
                return Err("tubes.wall_m must be thinner than the radius".into());
            }
        }
        if self.mass_kg.is_some_and(|m| m.is_nan() || m <= 0.0) || self.density_kg_m3 <= 0.0 {
            return Err("tubes.mass_kg and density_kg_m3 must be positive".into());
        }
        if !(3..=1024).contains(&self.segments) {
            return Err("tubes.segments must be 3…1024".into());
        }
        Ok(())
    }

    /// The dimensions of tube `i` (drawn from `seed`).
    pub fn dims(&self, seed: u64, i: u32) -> TubeDims {
        let mut rng = crate::scene::scene_rng(seed, u64::from(i), u32::MAX);
        let mut u = |r: [f64; 2]| {
            if r[1] > r[0] {
                rng.random_range(r[0]..r[1])
            } else {
                r[0]
            }
        };
        let length_m = u(self.length_m);
        let diameter_m = u(self.diameter_m);
        let wall_m = self.wall_m.map(&mut u);
        TubeDims {
            length_m,
            diameter_m,
            wall_m,
            caps: self.caps,
            mass_kg: self.mass_kg,
            density_kg_m3: self.density_kg_m3,
            segments: self.segments,
        }
    }
}

/// A mesh file to convert.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MeshItem {
    /// OBJ or STL file, relative to the pipeline file.
    pub path: PathBuf,
    /// Its id (default: the file stem, or the folder name for generic stems such as
    /// `textured_simple_reoriented` or `model`).
    #[serde(default)]
    pub object_id: Option<String>,
    /// `{factor: 1.0}` (file in metres), `{size_m: 0.15}` (largest side) or `{fit_view: 0.5}`
    /// (default: half the camera footprint's short side).
    #[serde(default)]
    pub scale: MeshScale,
    /// Mass, kg (default: density × volume).
    #[serde(default)]
    pub mass_kg: Option<f64>,
    /// Density, kg/m³ (default 600).
    #[serde(default = "default_mesh_density")]
    pub density_kg_m3: f64,
}

fn default_mesh_density() -> f64 {
    600.0
}

/// The camera a `fit_view` scale refers to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FitCamera {
    /// `d435` (default), `reference` or `{custom: {…}}`.
    #[serde(default = "default_d435")]
    pub intrinsics: IntrinsicsSpec,
    /// Height above the ground, metres (default 0.4).
    #[serde(default = "default_cam_height")]
    pub height_m: f64,
}

fn default_d435() -> IntrinsicsSpec {
    IntrinsicsSpec::D435
}
fn default_cam_height() -> f64 {
    0.4
}

impl Default for FitCamera {
    fn default() -> Self {
        FitCamera {
            intrinsics: default_d435(),
            height_m: default_cam_height(),
        }
    }
}

/// Params of an `objects` stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectsParams {
    /// Parametric tubes (default: one reference tube); `null` for none.
    #[serde(default = "default_tubes")]
    pub tubes: Option<TubeSet>,
    /// Mesh files to convert (default none).
    #[serde(default)]
    pub meshes: Vec<MeshItem>,
    /// Camera for `fit_view` scales (default D435 at 0.4 m).
    #[serde(default)]
    pub camera: FitCamera,
    /// V-HACD settings (default resolution 64, concavity 0.01, at most 16 parts).
    #[serde(default)]
    pub vhacd: VhacdSpec,
    /// Seed of the tube dimension draws (default 0).
    #[serde(default)]
    pub seed: u64,
}

#[allow(clippy::unnecessary_wraps)] // A serde default for an optional field.
fn default_tubes() -> Option<TubeSet> {
    Some(TubeSet::default())
}

/// Builds object models (parametric tubes and converted meshes) with their URDF.
#[derive(Debug, Default)]
pub struct ObjectsStage;

fn mesh_object_id(item: &MeshItem) -> String {
    if let Some(id) = &item.object_id {
        return id.clone();
    }
    let stem = item
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let generic = stem.starts_with("textured")
        || ["model", "mesh", "nontextured", "visual", "collision"].contains(&stem.as_str());
    let name = if generic {
        item.path
            .parent()
            .and_then(|p| p.file_name())
            .map_or(stem, |n| n.to_string_lossy().into_owned())
    } else {
        stem
    };
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn record(model: &ObjectModel, urdf_rel: String) -> ObjectRecord {
    let v = |p: crate::math::Vec3| p.as_dvec3().to_array().to_vec();
    ObjectRecord {
        object_id: model.object_id.clone(),
        kind: model.kind.name().into(),
        source_path: model.source_path.clone(),
        scale: model.scale,
        mass_kg: model.mass.mass_kg,
        com_m: model.mass.com_m.to_vec(),
        inertia_kgm2: model.mass.inertia_kgm2.to_vec(),
        convex_parts: model.parts.len() as u32,
        urdf_path: urdf_rel,
        bbox_min_m: v(model.bbox_min_m),
        bbox_max_m: v(model.bbox_max_m),
    }
}

impl StageKind for ObjectsStage {
    type Params = ObjectsParams;
    const KIND: &'static str = "objects";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(crate::objects_table::OBJECTS)];

    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }

    fn describe(&self) -> &'static str {
        "build object models (parametric tubes, OBJ/STL meshes): V-HACD collision parts, mass, inertia, URDF; writes an objects table"
    }

    fn validate(
        &self,
        p: &ObjectsParams,
        _inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        if let Some(t) = &p.tubes {
            t.validate()?;
        }
        if p.tubes.as_ref().is_none_or(|t| t.count == 0) && p.meshes.is_empty() {
            return Err("objects: no tubes and no meshes".into());
        }
        p.camera.intrinsics.intrinsics().validate()?;
        for m in &p.meshes {
            let ok = match m.scale {
                MeshScale::Factor(v) | MeshScale::SizeM(v) | MeshScale::FitView(v) => {
                    v > 0.0 && v.is_finite()
                }
            };
            if !ok {
                return Err(format!(
                    "meshes {}: scale must be positive",
                    m.path.display()
                ));
            }
        }
        let mut ids: Vec<String> = p.meshes.iter().map(mesh_object_id).collect();
        ids.sort();
        if let Some([a, _]) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!(
                "meshes: two objects have the id `{a}`; set object_id"
            ));
        }
        if !(1..=1024).contains(&p.vhacd.resolution) || p.vhacd.max_convex_hulls == 0 {
            return Err("vhacd: resolution must be 1…1024 and max_convex_hulls ≥ 1".into());
        }
        Ok(())
    }

    fn source_paths(&self, p: &ObjectsParams, base_dir: &Path) -> Vec<PathBuf> {
        p.meshes.iter().map(|m| base_dir.join(&m.path)).collect()
    }

    fn run(&self, p: &ObjectsParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut models: Vec<ObjectModel> = Vec::new();
        if let Some(t) = &p.tubes {
            for i in 0..t.count {
                models.push(tube_model(&format!("tube_{i:03}"), &t.dims(p.seed, i)));
            }
        }
        let view = ViewFit {
            intrinsics: p.camera.intrinsics.intrinsics(),
            height_m: p.camera.height_m,
        };
        let bar = ctx.progress(p.meshes.len() as u64, "meshes");
        let converted: Vec<_> = p
            .meshes
            .par_iter()
            .map(|m| {
                let opts = MeshConvert {
                    scale: m.scale,
                    view,
                    mass_kg: m.mass_kg,
                    density_kg_m3: m.density_kg_m3,
                    vhacd: p.vhacd,
                };
                let r = convert_mesh(&mesh_object_id(m), &ctx.resolve(&m.path), &opts);
                bar.inc(1);
                r
            })
            .collect();
        bar.finish_and_clear();
        let mut skipped = Vec::new();
        for c in converted {
            match c {
                Ok(c) => {
                    for n in &c.notes {
                        ctx.warn(n);
                    }
                    models.push(c.model);
                }
                Err(e) => {
                    ctx.warn(format!("skipped: {e}"));
                    skipped.push(e.to_string());
                }
            }
        }
        if models.is_empty() {
            return Err(StageError::msg(format!(
                "objects: every mesh failed: {}",
                skipped.join("; ")
            )));
        }
        let mut rows = Vec::with_capacity(models.len());
        for m in &models {
            let rel = format!("meshes/{}/model.urdf", m.object_id);
            let dir = ctx.out_path(format!("meshes/{}/x", m.object_id))?;
            let dir = dir.parent().expect("has a parent").to_owned();
            write_urdf(m, &dir).map_err(|e| StageError::Other(Box::new(e)))?;
            ctx.info(format!(
                "{}: {:.4} kg, {} convex parts, scale {:.4}",
                m.object_id,
                m.mass.mass_kg,
                m.parts.len(),
                m.scale
            ));
            rows.push(record(m, rel));
        }
        let mut writer = ctx.writer(OBJECTS)?;
        writer.write_rows(&rows)?;
        writer.finish()?;
        ctx.info(format!(
            "wrote {} objects; skipped {} mesh(es){}",
            rows.len(),
            skipped.len(),
            if skipped.is_empty() {
                String::new()
            } else {
                format!(": {}", skipped.join("; "))
            }
        ));
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// simulate

/// Params of a `simulate` stage: its scene spec, one type.
pub type SimulateParams = SceneSpec;

/// Simulates N scenes in parallel and writes their `scenes` rows.
#[derive(Debug, Default)]
pub struct SimulateStage;

impl StageKind for SimulateStage {
    type Params = SimulateParams;
    const KIND: &'static str = "simulate";
    /// 2: rolling friction for every contact pair (ground and rocks included); DEM and
    /// heightmap grounds gain a mirrored rim.
    const VERSION: u32 = 2;
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::SCENES),
        grasp_engine::Output::Artifact(crate::recipe::SCENE_RECIPE),
    ];

    /// Object models when an input has them (else its parametric tube).
    fn reads(&self, _params: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new().optional(OBJECTS.name)
    }

    fn describe(&self) -> &'static str {
        "simulate planetary scenes (terrain, rocks, a dropped object settled with rapier3d) and render RGB-D + mask into scenes"
    }

    fn shardable(&self) -> bool {
        true
    }

    fn validate(
        &self,
        p: &SimulateParams,
        _inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        if p.scenes == 0 {
            return Err("scenes must be at least 1".into());
        }
        p.tube.validate()?;
        p.validate()
    }

    fn source_paths(&self, p: &SimulateParams, base_dir: &Path) -> Vec<PathBuf> {
        p.ground
            .source_path()
            .map(|s| base_dir.join(s))
            .into_iter()
            .collect()
    }

    fn run(&self, p: &SimulateParams, ctx: &StageContext) -> Result<(), StageError> {
        let inputs = input_objects(&ctx.inputs).map_err(|e| StageError::Other(Box::new(e)))?;
        // The recipe first: it names the object of every scene, for label and execute.
        let recipe = SceneRecipe::new(p, &inputs);
        recipe
            .write(&ctx.out_dir)
            .map_err(|e| StageError::Other(Box::new(e)))?;
        let objects = recipe
            .resolve_objects(
                &ctx.stage,
                &inputs.into_iter().map(|(m, _)| m).collect::<Vec<_>>(),
            )
            .map_err(|e| StageError::Other(Box::new(e)))?;
        let terrain = TerrainSource::load(&p.ground, &ctx.base_dir)
            .map_err(|e| StageError::Other(Box::new(e)))?;
        let indices: Vec<u64> = (0..p.scenes)
            .filter(|i| ctx.shard.is_none_or(|s| s.owns(*i as usize)))
            .collect();
        ctx.info(format!(
            "{} scenes ({} objects, ground {}, seed {})",
            indices.len(),
            objects.len(),
            p.ground.label(),
            p.seed
        ));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(p.threads)
            .build()
            .map_err(|e| StageError::msg(format!("thread pool: {e}")))?;
        let bar = ctx.progress(indices.len() as u64, "scenes");
        let mut w = ctx.writer(Table::Scenes)?;
        let (mut made, mut failed) = (0usize, Vec::new());
        let mut failures: BTreeMap<(String, &'static str), usize> = BTreeMap::new();
        let chunk = (pool.current_num_threads() * 4).max(8);
        for part in indices.chunks(chunk) {
            let results: Vec<Result<SceneRecord, (String, &'static str, String)>> =
                pool.install(|| {
                    part.par_iter()
                        .map(|&i| {
                            let object = &objects[(i % objects.len() as u64) as usize];
                            let r = generate_scene(p, &terrain, object, p.seed, i)
                                .map(|s| s.record(&object.source_path))
                                .map_err(|e| {
                                    (
                                        object.object_id.clone(),
                                        e.reason(),
                                        grasp_schema::error::chain(&e).to_string(),
                                    )
                                });
                            bar.inc(1);
                            r
                        })
                        .collect()
                });
            let mut rows = Vec::with_capacity(results.len());
            for r in results {
                match r {
                    Ok(row) => rows.push(row),
                    Err((object_id, reason, message)) => {
                        ctx.warn(format!("scene failed: {message}"));
                        *failures.entry((object_id, reason)).or_insert(0usize) += 1;
                        failed.push(message);
                    }
                }
            }
            made += rows.len();
            w.write_records(&rows)?;
        }
        bar.finish_and_clear();
        w.finish()?;
        ctx.info(format!("made {made} scenes, {} failed", failed.len()));
        if !failures.is_empty() {
            // Which objects are lost, and why: a lost scene biases the sample (round objects
            // roll away more often than boxes).
            let summary: Vec<String> = failures
                .iter()
                .map(|((object, reason), n)| format!("{object}: {n} {reason}"))
                .collect();
            ctx.warn(format!("failed scenes per object: {}", summary.join("; ")));
        }
        if made == 0 && !indices.is_empty() {
            return Err(StageError::msg(format!(
                "every scene failed; first: {}",
                failed.first().map_or("", String::as_str)
            )));
        }
        Ok(())
    }
}
