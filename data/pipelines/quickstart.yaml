# The quickstart: the whole chain at small scale on the real sample data beside the repository
# (../shared/data), in a local workspace. Run from the repository root:
#
#     cargo run --release -p grasp-cli -- run data/pipelines/quickstart.yaml
#
# Paths are relative to this file. The chain: ingest public samples → split → augment; objects →
# simulate Mars scenes → label them by gripper trials (reference and antipodal samplers) →
# object-wise holdout (two whole objects never seen in training); train the whole network on
# the public data (the reference's frozen-backbone head phase needs ImageNet weights, which
# these machines cannot download: `freeze: backbone` is refused without them), a small
# hyper-parameter search and the fine-tuning on the simulated scenes from its best trial;
# beside it the dense grasp map on the same split; evaluate the predictions (matches) and execute
# both models' grasps of the held-out objects in the simulator (closed loop); a report
# (stages/report/v-*/report/index.html). About 10 minutes on 2 cores after the release build.
# The study sized for this machine is data/pipelines/mars-study.yaml; the reference study's
# configuration is data/pipelines/reference.yaml.
workspace: ../../runs/quickstart
stages:
  jacquard:
    kind: ingest
    description: The Jacquard sample views (4 objects, 18 views, 2172 grasps).
    params: { format: jacquard, root: ../../../shared/data/jacquard/Jacquard_Samples/Samples }
  cornell:
    kind: ingest
    description: Cornell sample images with generated depth (no labels in the sample).
    params: { format: cornell, root: ../../../shared/data/cornell }
  graspnet:
    kind: ingest
    description: One GraspNet-1Billion RealSense frame (flat layout, no labels in the sample).
    params: { format: graspnet, root: ../../../shared/data/graspnet/doc/example_data, batch_size: 4 }
  splits:
    kind: split
    inputs: [jacquard, cornell, graspnet]
    description: Object-wise 5-fold split of every ingested scene.
    params: { scheme: object_wise, k: 5, seed: 7 }
  augmented:
    kind: augment
    inputs: [jacquard]
    description: Two augmented 224×224 copies of every Jacquard view, labels transformed exactly.
    params: { copies: 2, seed: 7, transform: { output_size: [224, 224] } }
  objects:
    kind: objects
    description: Eight parametric sample tubes and the YCB banana (V-HACD collision parts, mass, inertia, URDF).
    params:
      tubes: { count: 8 }
      seed: 7
      meshes:
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj, scale: { factor: 1.0 } }
  sim:
    kind: simulate
    inputs: [objects]
    description: Mars scenes on the HiRISE DTM crop with rocks and a low sun.
    params:
      scenes: 240
      seed: 7
      physics: { gravity: mars }
      ground: { type: dem, path: ../../../shared/data/terrain/mars_hirise/examples/data/mars_dtm.npy, metres_per_px: 1.01, cell_m: 0.01, vertical_scale: 0.25 }
      rocks: { count: 6, radius_m: [0.004, 0.02] }
      # The camera points at where the object came to rest (anywhere in the middle of the view),
      # and the DEM's mirrored rim (ground.rim_m, 0.15 m by default) catches what rolls off the
      # crop: no scene is lost to the terrain.
      camera: { aim: object, aim_offset_m: 0.08 }
      lighting: { sun_elevation_deg: [10, 35] }
  public:
    kind: train
    inputs: [jacquard, splits]
    description: Phase 1 at small scale, the whole network on the public data (no ImageNet weights here, so no frozen-backbone head phase).
    params: &small
      arch: resnet18
      image_size: 128
      head_hidden: 256
      angle_encoding: sin_cos
      freeze: none
      batch_size: 16
      epochs: 4
      split: { scheme: object_wise_5fold, fold: 1 }
      optimizer: { kind: adam, lr: 0.001 }
      seed: 7
  label:
    kind: label
    inputs: [sim, objects]
    description: Monte-Carlo grasp trials of the Robotiq 2F-85 (its URDF's linkage, the z-limit for the closing fingertips) on every Mars scene, half the reference's random draws, half antipodal proposals; successes and failures kept.
    params:
      sampling: { trials_per_scene: 24, sampler: mixed }
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      protocol: { z_limit_tips: closing }
      seed: 7
      record: { scenes: [0], trials: [0] }
  sim_splits:
    kind: split
    inputs: [sim]
    description: Object-wise holdout of the simulated scenes (whole objects unseen in training).
    params: { scheme: object_wise, val_fraction: 0.25, seed: 7 }
  tune:
    kind: search
    inputs: [public, sim, label, sim_splits]
    description: Hyper-parameter search for the fine-tuning phase (TPE, median pruning); resumes from its trials table.
    params:
      train:
        <<: *small
        init_from: public
        split: { scheme: object_wise_holdout }
        epochs: 2
        predictions: false
        tensorboard: false
      space:
        optimizer.lr: { type: log_uniform, low: 1.0e-4, high: 3.0e-3 }
        dropout: { type: uniform, low: 0.0, high: 0.5 }
      objective: { metric: accuracy, subset: val, direction: maximize, reduce: best }
      sampler: { kind: tpe, n_startup_trials: 3 }
      pruner: { kind: median, n_startup_trials: 2, n_warmup_epochs: 1 }
      n_trials: 4
      seed: 7
  finetune:
    kind: train
    inputs: [tune, sim, label, sim_splits]
    description: Phase 2, fine-tune on the simulated planetary scenes from the search's best trial (itself from phase 1's best checkpoint).
    params:
      <<: *small
      init_from: tune
      split: { scheme: object_wise_holdout }
      epochs: 12
      early_stopping_patience: 6
      optimizer: { kind: adam, lr: 0.0005 }
  finetune_map:
    kind: train
    inputs: [public, sim, label, sim_splits]
    description: The dense grasp map (per-cell quality, angle, width) on the same split, from phase 1's backbone, trained on every trial, failures as negatives.
    params:
      <<: *small
      head: grasp_map
      head_hidden: 64
      init_from: public
      split: { scheme: object_wise_holdout }
      epochs: 12
      early_stopping_patience: 6
      optimizer: { kind: adam, lr: 0.001 }
  evaluate:
    kind: evaluate
    inputs: [public, finetune, finetune_map, jacquard, label]
    description: Every prediction against every ground-truth rectangle of its scene.
  execute:
    kind: execute
    inputs: [finetune, sim, objects]
    description: Closed loop, the fine-tuned model's predictions on the held-out objects' scenes executed by the simulated gripper.
    params:
      subset: val
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      protocol: { z_limit_tips: closing }
  execute_map:
    kind: execute
    inputs: [finetune_map, sim, objects]
    description: Closed loop, the grasp map's top-1 grasps on the held-out objects.
    params:
      subset: val
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      protocol: { z_limit_tips: closing }
  report:
    kind: report
    inputs: [jacquard, cornell, graspnet, splits, augmented, sim, label, sim_splits, public, tune, finetune, finetune_map, evaluate, execute, execute_map]
    params: { title: grasp quickstart }
