//! The physical scenes behind a `simulate` output, regenerated on demand.
//!
//! A `scenes` row holds images, not physics. Rather than storing rapier worlds, a trial stage
//! **regenerates** each scene from the `simulate` stage's validated params (recorded in its
//! manifest) and its index: `grasp-sim` draws every scene from `(seed, index, attempt)` alone,
//! so the regenerated scene is the very one that was written (same settled state, same
//! render; `tests/label_stage.rs` checks the rows are byte-identical). The object models come
//! from the `objects` output the `simulate` stage read (found through its manifest's inputs
//! in the same workspace), or from an `objects` table among the trial stage's own inputs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use grasp_engine::InputOutput;
use grasp_schema::error::chain;
use grasp_sim::objects::{ObjectKind, ObjectModel, read_urdf, tube_model};
use grasp_sim::objects_table::{OBJECTS_TABLE, read_objects};
use grasp_sim::scene::{SceneError, SceneSpec, SimScene, generate_scene, scene_id};
use grasp_sim::stage::SimulateParams;
use grasp_sim::terrain::TerrainSource;

/// Why the scenes could not be recovered.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    #[error("the params of `{stage}` in {manifest} are not simulate params: {message}")]
    Params {
        stage: String,
        manifest: PathBuf,
        message: String,
    },
    #[error("objects of `{stage}`: {message} ({path})")]
    Objects {
        stage: String,
        path: PathBuf,
        message: String,
    },
    #[error("ground of the simulate stage: {0}")]
    Ground(String),
}

/// Every scene of a `simulate` output, by index and by id.
pub struct SceneCatalog {
    pub params: SimulateParams,
    pub spec: SceneSpec,
    pub terrain: TerrainSource,
    pub objects: Vec<Arc<ObjectModel>>,
    ids: HashMap<String, u64>,
}

impl std::fmt::Debug for SceneCatalog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneCatalog")
            .field("scenes", &self.params.scenes)
            .field("objects", &self.objects.len())
            .finish_non_exhaustive()
    }
}

/// Whether a committed output holds an `objects` table. The `objects` stage writes its table
/// as plain files (`objects/part-*.parquet` beside the meshes), so it is listed in the
/// manifest's `files`, not its `tables`: look at both, and at the folder itself.
pub fn has_objects_table(manifest: &grasp_io::Manifest, version_dir: &Path) -> bool {
    let prefix = format!("{OBJECTS_TABLE}/");
    manifest.tables.contains_key(OBJECTS_TABLE)
        || manifest.files.iter().any(|f| f.starts_with(&prefix))
        || version_dir.join(OBJECTS_TABLE).is_dir()
}

/// Reads an `objects` table folder (URDFs relative to `version_dir`).
pub fn read_object_models(
    stage: &str,
    version_dir: &Path,
) -> Result<Vec<Arc<ObjectModel>>, CatalogError> {
    let dir = version_dir.join(OBJECTS_TABLE);
    let rows = read_objects(&dir).map_err(|e| CatalogError::Objects {
        stage: stage.into(),
        path: dir.clone(),
        message: chain(&e).to_string(),
    })?;
    let mut out = Vec::with_capacity(rows.len());
    for r in rows {
        let kind = if r.kind == "tube" {
            ObjectKind::Tube
        } else {
            ObjectKind::Mesh
        };
        let urdf = version_dir.join(&r.urdf_path);
        let m = read_urdf(&r.object_id, kind, &r.source_path, r.scale, &urdf).map_err(|e| {
            CatalogError::Objects {
                stage: stage.into(),
                path: urdf.clone(),
                message: chain(&e).to_string(),
            }
        })?;
        out.push(Arc::new(m));
    }
    Ok(out)
}

impl SceneCatalog {
    /// A catalog from simulate params and the objects it used (empty: its default tube).
    pub fn new(
        params: SimulateParams,
        mut objects: Vec<Arc<ObjectModel>>,
        base_dir: &Path,
    ) -> Result<SceneCatalog, CatalogError> {
        let spec = params.scene_spec();
        if objects.is_empty() {
            objects.push(Arc::new(tube_model("tube_000", &params.tube.dims(0, 0))));
        }
        let terrain = TerrainSource::load(&spec.ground, base_dir)
            .map_err(|e| CatalogError::Ground(chain(&e).to_string()))?;
        let ids = (0..params.scenes)
            .map(|i| {
                let o = &objects[(i % objects.len() as u64) as usize];
                (scene_id(&spec, &o.object_id, params.seed, i), i)
            })
            .collect();
        Ok(SceneCatalog {
            params,
            spec,
            terrain,
            objects,
            ids,
        })
    }

    /// The catalog of a committed `simulate` input. `extra_objects` (from the trial stage's
    /// own inputs) take precedence; otherwise the objects output the simulate stage read is
    /// found in the same workspace.
    pub fn from_input(
        input: &InputOutput,
        extra_objects: Vec<Arc<ObjectModel>>,
        base_dir: &Path,
    ) -> Result<SceneCatalog, CatalogError> {
        let params: SimulateParams = serde_json::from_value(input.manifest.params.clone())
            .map_err(|e| CatalogError::Params {
                stage: input.stage.clone(),
                manifest: input.dir.clone(),
                message: e.to_string(),
            })?;
        let mut objects = extra_objects;
        if objects.is_empty() {
            // <root>/stages/<output>/v-<run>: the workspace root is three levels up.
            if let Some(root) = input
                .dir
                .parent()
                .and_then(Path::parent)
                .and_then(Path::parent)
            {
                let ws = grasp_io::Workspace::new(root);
                for (name, fingerprint) in &input.manifest.inputs {
                    let Ok(Some(m)) = ws.read_manifest(name) else {
                        continue;
                    };
                    let version_dir = ws.output_dir(name).join(&m.version);
                    if &m.fingerprint != fingerprint || !has_objects_table(&m, &version_dir) {
                        continue;
                    }
                    objects.extend(read_object_models(name, &version_dir)?);
                }
            }
        }
        SceneCatalog::new(params, objects, base_dir)
    }

    /// Number of scene indices.
    pub fn len(&self) -> u64 {
        self.params.scenes
    }

    pub fn is_empty(&self) -> bool {
        self.params.scenes == 0
    }

    /// The index of a scene id.
    pub fn index_of(&self, scene_id: &str) -> Option<u64> {
        self.ids.get(scene_id).copied()
    }

    /// The object of scene `index`.
    pub fn object(&self, index: u64) -> &Arc<ObjectModel> {
        &self.objects[(index % self.objects.len() as u64) as usize]
    }

    /// Regenerates scene `index` exactly.
    pub fn scene(&self, index: u64) -> Result<SimScene, SceneError> {
        generate_scene(
            &self.spec,
            &self.terrain,
            self.object(index),
            self.params.seed,
            index,
        )
    }
}
