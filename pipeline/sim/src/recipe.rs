//! The scene recipe: what a `simulate` stage publishes beside its `scenes` so that a later
//! stage (`label`, `execute`) can regenerate every scene exactly, without reading another
//! stage's params or climbing the workspace's folders.
//!
//! A `scenes` row holds images, not physics; `grasp-sim` draws scene `i` from
//! `(params, object, seed, i)` alone, so the recipe is the validated params and the object of
//! every scene (scene `i` uses `objects[i % objects.len()]`). Object models themselves stay
//! in the `objects` table of the stage that owns them: the recipe names them (id, source,
//! scale) and the reader takes them from its own inputs, so the arrow from `objects` to
//! `label` is a table like every other.
//!
//! The recipe is one JSON file, `scene_recipe/recipe.json` in the simulate stage's output (a
//! folder, so that shard outputs merge into one file: every shard writes the same recipe).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::objects::{ObjectKind, ObjectModel, tube_model};
use crate::stage::SimulateParams;

/// The artifact's name, as `simulate` declares it and `label` / `execute` read it.
pub const SCENE_RECIPE: &str = "scene_recipe";

/// The recipe's file, relative to the stage output.
pub const RECIPE_FILE: &str = "scene_recipe/recipe.json";

/// Version of the recipe's layout.
pub const RECIPE_VERSION: u32 = 1;

/// Everything needed to regenerate the scenes of a `simulate` output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneRecipe {
    pub recipe_version: u32,
    /// The simulate stage's params, validated.
    pub simulate: SimulateParams,
    /// The object of scene `i` is `objects[i % objects.len()]`.
    pub objects: Vec<ObjectRef>,
}

/// One object a simulate stage dropped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectRef {
    pub object_id: String,
    pub kind: ObjectKind,
    /// The source mesh, or the tube generator's description.
    pub source_path: String,
    pub scale: f64,
    /// Where the model came from.
    pub origin: ObjectOrigin,
}

/// Where a recipe's object model lives.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ObjectOrigin {
    /// A row of the `objects` table of input stage `stage` of the simulate stage.
    ObjectsTable { stage: String },
    /// The simulate params' own tube (`tube`), made again from them.
    DefaultTube,
}

/// Why a recipe could not be read or its objects found.
#[derive(Debug, thiserror::Error)]
pub enum RecipeError {
    #[error("reading the scene recipe {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the scene recipe {path} is not valid")]
    Parse {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error(
        "the scene recipe {path} has version {found}; this grasp reads version {RECIPE_VERSION} (run the simulate stage again)"
    )]
    Version { path: PathBuf, found: u32 },
    #[error(
        "the scenes of `{stage}` use object `{object_id}` ({source_path}, scale {scale}) from the objects table of `{origin}`, but no input of this stage has it in an `objects` table: add `{origin}` to its inputs"
    )]
    MissingObject {
        stage: String,
        object_id: String,
        source_path: String,
        scale: f64,
        origin: String,
    },
    #[error("writing the scene recipe")]
    Write(#[source] grasp_io::IoError),
}

impl SceneRecipe {
    /// The recipe of a simulate stage with `params` that drops `objects` (from the `objects`
    /// tables of its inputs, `origins[k]` naming the stage of `objects[k]`) or, when there are
    /// none, its default tube.
    pub fn new(params: &SimulateParams, objects: &[(Arc<ObjectModel>, String)]) -> SceneRecipe {
        let objects = if objects.is_empty() {
            let tube = default_tube(params);
            vec![ObjectRef {
                object_id: tube.object_id.clone(),
                kind: tube.kind,
                source_path: tube.source_path.clone(),
                scale: tube.scale,
                origin: ObjectOrigin::DefaultTube,
            }]
        } else {
            objects
                .iter()
                .map(|(m, stage)| ObjectRef {
                    object_id: m.object_id.clone(),
                    kind: m.kind,
                    source_path: m.source_path.clone(),
                    scale: m.scale,
                    origin: ObjectOrigin::ObjectsTable {
                        stage: stage.clone(),
                    },
                })
                .collect()
        };
        SceneRecipe {
            recipe_version: RECIPE_VERSION,
            simulate: params.clone(),
            objects,
        }
    }

    /// Writes the recipe into a stage output folder (`scene_recipe/recipe.json`), atomically.
    pub fn write(&self, out_dir: &Path) -> Result<(), RecipeError> {
        let text = serde_json::to_string_pretty(self).expect("a recipe serialises");
        grasp_io::write_atomic(&out_dir.join(RECIPE_FILE), text.as_bytes())
            .map_err(RecipeError::Write)
    }

    /// Reads the recipe of a committed stage output folder.
    pub fn read(version_dir: &Path) -> Result<SceneRecipe, RecipeError> {
        /// The version alone, read first, so that a recipe of another layout says so rather
        /// than failing on a field.
        #[derive(Deserialize)]
        struct Version {
            recipe_version: u32,
        }
        let path = version_dir.join(RECIPE_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| RecipeError::Read {
            path: path.clone(),
            source,
        })?;
        let found = serde_json::from_str::<Version>(&text)
            .map_err(|source| RecipeError::Parse {
                path: path.clone(),
                source,
            })?
            .recipe_version;
        if found != RECIPE_VERSION {
            return Err(RecipeError::Version { path, found });
        }
        serde_json::from_str(&text).map_err(|source| RecipeError::Parse { path, source })
    }

    /// The recipe's object models in scene order, taken from `available` (the models of the
    /// reading stage's `objects` inputs) by id, source and scale; the default tube is made
    /// again from the params. `stage` names the simulate stage, for the error.
    pub fn resolve_objects(
        &self,
        stage: &str,
        available: &[Arc<ObjectModel>],
    ) -> Result<Vec<Arc<ObjectModel>>, RecipeError> {
        self.objects
            .iter()
            .map(|r| match &r.origin {
                ObjectOrigin::DefaultTube => Ok(Arc::new(default_tube(&self.simulate))),
                ObjectOrigin::ObjectsTable { stage: origin } => available
                    .iter()
                    .find(|m| {
                        m.object_id == r.object_id
                            && m.source_path == r.source_path
                            && m.scale == r.scale
                    })
                    .cloned()
                    .ok_or_else(|| RecipeError::MissingObject {
                        stage: stage.to_owned(),
                        object_id: r.object_id.clone(),
                        source_path: r.source_path.clone(),
                        scale: r.scale,
                        origin: origin.clone(),
                    }),
            })
            .collect()
    }
}

/// Whether a committed output has a scene recipe (its manifest lists the file).
pub fn has_recipe(manifest: &grasp_io::Manifest) -> bool {
    manifest.files.iter().any(|f| f == RECIPE_FILE)
}

/// The tube a simulate stage drops when no input has an `objects` table.
pub fn default_tube(params: &SimulateParams) -> ObjectModel {
    tube_model("tube_000", &params.tube.dims(0, 0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recipe_round_trips_and_resolves_its_objects() {
        let params = SimulateParams::default();
        let banana = Arc::new(ObjectModel {
            object_id: "banana".into(),
            ..default_tube(&params)
        });
        let recipe = SceneRecipe::new(&params, &[(banana.clone(), "objects".into())]);
        let dir = tempfile::tempdir().unwrap();
        recipe.write(dir.path()).unwrap();
        let back = SceneRecipe::read(dir.path()).unwrap();
        assert_eq!(back, recipe);
        let models = back.resolve_objects("sim", &[banana]).unwrap();
        assert_eq!(models[0].object_id, "banana");
        // Without the objects input, the error names the object and the stage to add.
        let e = back.resolve_objects("sim", &[]).unwrap_err().to_string();
        assert!(e.contains("`banana`") && e.contains("add `objects`"), "{e}");
    }

    #[test]
    fn the_default_tube_is_made_again_from_the_params() {
        let params = SimulateParams::default();
        let recipe = SceneRecipe::new(&params, &[]);
        assert_eq!(recipe.objects[0].origin, ObjectOrigin::DefaultTube);
        let models = recipe.resolve_objects("sim", &[]).unwrap();
        assert_eq!(models[0].object_id, "tube_000");
        assert_eq!(models[0].source_path, default_tube(&params).source_path);
    }

    #[test]
    fn a_recipe_of_another_version_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(RECIPE_FILE);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, r#"{"recipe_version": 99}"#).unwrap();
        let e = SceneRecipe::read(dir.path()).unwrap_err();
        assert!(matches!(e, RecipeError::Version { found: 99, .. }), "{e:?}");
        std::fs::write(&path, "{ not json").unwrap();
        let e = SceneRecipe::read(dir.path()).unwrap_err();
        assert!(matches!(e, RecipeError::Parse { .. }), "{e:?}");
    }
}
