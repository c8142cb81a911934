# The quickstart: the whole chain at small scale on the real sample data beside the repository
# (../shared/data), in a local workspace. Run from the repository root:
#
#     cargo run -p grasp-cli -- run data/pipelines/quickstart.yaml
#
# Paths are relative to this file. The chain: ingest public samples → split → augment; objects →
# simulate Mars scenes → label them by gripper trials → split; train in the reference's three
# phases at small scale (head only on public data → whole network → fine-tune on the simulated
# scenes, starting from the best trial of a small hyper-parameter search); evaluate the
# predictions (matches) and execute the fine-tuned model's grasps in the simulator (closed
# loop); a report of everything (stages/report/v-*/report/index.html).
# The reference study's configuration is data/pipelines/reference.yaml.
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
    description: Three parametric sample tubes and two YCB tools (V-HACD collision parts, mass, inertia, URDF).
    params:
      tubes: { count: 3 }
      seed: 7
      meshes:
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj, scale: { factor: 1.0 } }
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbMasterChefCan/textured_simple_reoriented.obj, scale: { factor: 1.0 }, density_kg_m3: 400 }
  sim:
    kind: simulate
    inputs: [objects]
    description: Mars scenes on the HiRISE DTM crop with rocks and a low sun.
    params:
      scenes: 48
      seed: 7
      physics: { gravity: mars }
      ground: { type: dem, path: ../../../shared/data/terrain/mars_hirise/examples/data/mars_dtm.npy, metres_per_px: 1.01, cell_m: 0.01, vertical_scale: 0.25 }
      rocks: { count: 6, radius_m: [0.004, 0.02] }
      lighting: { sun_elevation_deg: [10, 35] }
  head:
    kind: train
    inputs: [jacquard, splits]
    description: Phase 1 of the reference schedule at small scale, head only on public data.
    params: &small
      arch: resnet18
      image_size: 112
      head_hidden: 256
      freeze: backbone
      batch_size: 8
      epochs: 4
      split: { scheme: object_wise_5fold, fold: 1 }
      optimizer: { kind: adam, lr: 0.001 }
      seed: 7
  full:
    kind: train
    inputs: [head, jacquard, splits]
    description: Phase 2, the whole network from phase 1's best checkpoint.
    params:
      <<: *small
      freeze: none
      init_from: head
      optimizer: { kind: adam, lr: 0.0002 }
  label:
    kind: label
    inputs: [sim, objects]
    description: Monte-Carlo grasp trials of the Robotiq 2F-85 (mapped to two pads) on every Mars scene, successes and failures kept.
    params:
      sampling: { trials_per_scene: 16 }
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      seed: 7
      record: { scenes: [0], trials: [0] }
  sim_splits:
    kind: split
    inputs: [label]
    description: Object-wise holdout of the simulated scenes (unseen objects in validation).
    params: { scheme: object_wise, k: 5, seed: 7 }
  tune:
    kind: search
    inputs: [full, label, sim_splits]
    description: Hyper-parameter search for the fine-tuning phase (TPE, median pruning); resumes from its trials table.
    params:
      train:
        <<: *small
        freeze: none
        init_from: full
        split: { scheme: object_wise_5fold, fold: 0 }
        epochs: 2
        predictions: false
        tensorboard: false
      space:
        optimizer.lr: { type: log_uniform, low: 1.0e-5, high: 1.0e-3 }
        dropout: { type: uniform, low: 0.0, high: 0.5 }
        optimizer.kind: { type: categorical, choices: [adam, sgd] }
      objective: { metric: loss, subset: val, direction: minimize, reduce: best }
      sampler: { kind: tpe, n_startup_trials: 3 }
      pruner: { kind: median, n_startup_trials: 2, n_warmup_epochs: 0 }
      n_trials: 6
      seed: 7
  finetune:
    kind: train
    inputs: [tune, label, sim_splits]
    description: Phase 3, fine-tune on the simulated planetary scenes from the search's best trial (itself from phase 2's best checkpoint).
    params:
      <<: *small
      freeze: none
      init_from: tune
      split: { scheme: object_wise_5fold, fold: 0 }
      optimizer: { kind: adam, lr: 0.0001 }
  evaluate:
    kind: evaluate
    inputs: [full, finetune, jacquard, label]
    description: Every prediction against every ground-truth rectangle of its scene.
  execute:
    kind: execute
    inputs: [finetune, sim, objects]
    description: Closed loop, the fine-tuned model's validation predictions executed by the simulated gripper.
    params:
      subset: val
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
  report:
    kind: report
    inputs: [jacquard, cornell, graspnet, splits, augmented, sim, label, sim_splits, head, full, tune, finetune, evaluate, execute]
    params: { title: grasp quickstart }
