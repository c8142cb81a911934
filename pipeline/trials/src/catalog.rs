//! The physical scenes behind a `simulate` output, regenerated on demand.
//!
//! A `scenes` row holds images, not physics. Rather than storing rapier worlds, a trial stage
//! **regenerates** each scene from the simulate stage's scene recipe (its declared artifact
//! `scene_recipe`: the validated params and the object of every scene) and its index:
//! `grasp-sim` draws every scene from `(seed, index, attempt)` alone, so the regenerated scene
//! is the very one that was written (same settled state, same render; `tests/label_stage.rs`
//! checks the rows are byte-identical). The object models come from the `objects` tables of
//! the trial stage's own inputs, matched to the recipe's by id, source and scale.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use grasp_engine::InputOutput;
use grasp_sim::objects::ObjectModel;
use grasp_sim::recipe::{RecipeError, SceneRecipe, default_tube};
use grasp_sim::scene::{SceneError, SceneSpec, SimScene, generate_scene, scene_id};
use grasp_sim::terrain::TerrainSource;

/// Why the scenes could not be recovered.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    #[error(transparent)]
    Recipe(#[from] RecipeError),
    #[error("ground of the simulate stage")]
    Ground(#[source] grasp_sim::terrain::TerrainError),
}

/// Every scene of a `simulate` output, by index and by id.
pub struct SceneCatalog {
    /// The simulate stage's params: its scene spec.
    pub spec: SceneSpec,
    pub terrain: TerrainSource,
    pub objects: Vec<Arc<ObjectModel>>,
    ids: HashMap<String, u64>,
}

impl std::fmt::Debug for SceneCatalog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneCatalog")
            .field("scenes", &self.spec.scenes)
            .field("objects", &self.objects.len())
            .finish_non_exhaustive()
    }
}

impl SceneCatalog {
    /// A catalog from a simulate stage's spec and the objects it used (empty: its default
    /// tube).
    pub fn new(
        spec: SceneSpec,
        mut objects: Vec<Arc<ObjectModel>>,
        base_dir: &Path,
    ) -> Result<SceneCatalog, CatalogError> {
        if objects.is_empty() {
            objects.push(Arc::new(default_tube(&spec)));
        }
        let terrain = TerrainSource::load(&spec.ground, base_dir).map_err(CatalogError::Ground)?;
        let ids = (0..spec.scenes)
            .map(|i| {
                let o = &objects[(i % objects.len() as u64) as usize];
                (scene_id(&spec, &o.object_id, spec.seed, i), i)
            })
            .collect();
        Ok(SceneCatalog {
            spec,
            terrain,
            objects,
            ids,
        })
    }

    /// The catalog of a committed `simulate` input, from its scene recipe; `objects` are the
    /// models of the trial stage's `objects` inputs.
    pub fn from_input(
        input: &InputOutput,
        objects: &[Arc<ObjectModel>],
        base_dir: &Path,
    ) -> Result<SceneCatalog, CatalogError> {
        let recipe = SceneRecipe::read(&input.dir)?;
        let objects = recipe.resolve_objects(&input.stage, objects)?;
        SceneCatalog::new(recipe.simulate, objects, base_dir)
    }

    /// Number of scene indices.
    pub fn len(&self) -> u64 {
        self.spec.scenes
    }

    pub fn is_empty(&self) -> bool {
        self.spec.scenes == 0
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
            self.spec.seed,
            index,
        )
    }
}
