# A model trained once, tested on new scenes: the grasp map of the Mars study
# (data/pipelines/mars-study.yaml, run it first) on freshly simulated scenes of other objects and
# another terrain: eight new tubes (other seed), a steeper DEM and more rocks, a lower sun. Run from the
# repository root, in a release build:
#
#     cargo run --release -p grasp-cli -- run data/pipelines/saved-model.yaml
#
# `predict` takes a checkpoint from outside this pipeline: a checkpoint folder (model.json +
# model.safetensors), a train stage's version folder, or a workspace's stage folder (its current
# version is used), relative to this file. Its predictions are a `predictions` table like a
# train stage's, so `evaluate` scores them against the new scenes' labels and `execute` runs
# them in the simulator. Swap the checkpoint for `../../runs/mars-study/stages/finetune` to test
# the regression model instead. About 5 minutes on 2 cores.
workspace: ../../runs/saved-model
stages:
  objects:
    kind: objects
    description: Eight parametric tubes that no model of the study has seen (another seed).
    params:
      tubes: { count: 8 }
      seed: 2027
  sim:
    kind: simulate
    inputs: [objects]
    description: New Mars scenes, a steeper terrain, more rocks, a lower sun.
    params:
      scenes: 120
      seed: 2027
      physics: { gravity: mars }
      ground: { type: dem, path: ../../../shared/data/terrain/mars_hirise/examples/data/mars_dtm.npy, metres_per_px: 1.01, cell_m: 0.01, vertical_scale: 0.4 }
      rocks: { count: 10, radius_m: [0.004, 0.025] }
      lighting: { sun_elevation_deg: [8, 25] }
  label:
    kind: label
    inputs: [sim, objects]
    description: Ground truth for the rectangle metric and the random-trial baseline (16 trials a scene, half antipodal).
    params:
      sampling: { trials_per_scene: 16, sampler: mixed }
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      seed: 2027
  saved:
    kind: predict
    inputs: [sim]
    description: The study's grasp map, a checkpoint from outside this pipeline.
    params: { checkpoint: ../../runs/mars-study/stages/finetune_map, subset: test }
  evaluate:
    kind: evaluate
    inputs: [saved, label]
  execute:
    kind: execute
    inputs: [saved, sim, objects]
    description: The saved model's top-1 grasps executed on the new scenes.
    params:
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
  report:
    kind: report
    inputs: [sim, label, saved, evaluate, execute]
    params: { title: grasp — a saved model on new scenes }
