//! The planetary simulation world: terrain, objects with generated physics models and a
//! synthetic RGB-D camera.
//!
//! - [`camera`]: pinhole intrinsics and pose, pixel ↔ 3-D mappings.
//! - [`raster`]: our own rasterizer (z-buffer, shadows, textures, instance mask).
//! - [`mesh`]: OBJ/STL reading and validation, procedural tubes, OBJ writing.
//! - [`objects`]: physics models of objects (V-HACD parts, mass, inertia) and their URDF.
//! - [`terrain`]: planes, DEM/PNG/procedural heightfields, rocks.
//! - [`world`]: the rapier3d world, settling, snapshots.
//! - [`scene`]: scene creation (drop, settle, render) and its `scenes` rows.
//! - [`stage`]: the `objects` and `simulate` stage kinds.
//! - [`objects_table`]: the `objects` stage table (schema and record; described in
//!   `schemas/objects.json`).
//! - [`bench`]: render and scene throughput for `grasp bench render|scene`.
//!
//! A pipeline with both stages (every param has a documented default):
//!
//! ```yaml
//! stages:
//!   objects:
//!     kind: objects
//!     params:
//!       tubes: { count: 4, length_m: [0.08, 0.15], diameter_m: [0.012, 0.03],
//!                wall_m: [0.001, 0.002], caps: one, mass_kg: null, density_kg_m3: 1200 }
//!       meshes:
//!         - { path: ../shared/data/ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj,
//!             scale: { factor: 1.0 } }
//!         - { path: ../shared/data/ycb/pybullet_object_models/ycb_objects/YcbMustardBottle/textured_simple_reoriented.obj,
//!             scale: { fit_view: 0.5 }, density_kg_m3: 400 }
//!   simulate:
//!     kind: simulate
//!     inputs: [objects]
//!     params:
//!       scenes: 1000
//!       seed: 7
//!       physics: { gravity: mars }          # or moon, earth, or a number in m/s²
//!       ground: { type: dem, path: ../shared/data/terrain/mars_hirise/examples/data/mars_dtm.npy,
//!                 metres_per_px: 1.01, cell_m: 0.01, vertical_scale: 0.25 }
//!       rocks: { count: 8, radius_m: [0.004, 0.025] }
//!       camera: { intrinsics: d435, height_m: 0.4, tilt_deg: [0, 20], aim: object }
//!       lighting: { sun_elevation_deg: [10, 30], haze_per_m: 0.3 }
//!       depth_noise: { sigma_at_1m_m: 0.001 }
//! ```
//!
//! For grasp trials: [`scene::SimScene::snapshot`] restores the settled world any number of
//! times ([`world::Snapshot::restore`]; its `physics` is a plain rapier `PhysicsWorld` to add a
//! gripper to), and [`camera::Camera::pixel_to_world`] maps a depth pixel to a 3-D point.

pub mod bench;
pub mod camera;
pub mod encode;
pub mod math;
pub mod mesh;
pub mod objects;
pub mod objects_table;
pub mod raster;
pub mod recipe;
pub mod scene;
pub mod stage;
pub mod terrain;
pub mod world;

pub use camera::{Camera, Intrinsics};
pub use raster::{Albedo, Frame, Haze, Instance, Lighting, Mesh, Renderer, Texture};
pub use world::{SimWorld, Snapshot};
