# The Mars study sized for one 2-core machine: does a model trained on simulated Mars scenes grasp
# objects it has never seen? Run from the repository root, in a release build:
#
#     cargo run --release -p grasp-cli -- run data/pipelines/mars-study.yaml
#     open runs/mars-study/stages/report/v-*/report/index.html
#
# The chain: parametric sample tubes and the four YCB development objects → simulated Mars scenes
# (HiRISE DTM terrain, rocks, a low sun) → Monte-Carlo trials of the Robotiq 2F-85 (mapped to two
# pads), half the reference's random draws and half antipodal proposals, every outcome kept → an
# object-wise holdout (whole objects never seen in training) → two models on the same split, side
# by side:
#   - `finetune`: the reference's regression head (ResNet-18, one rectangle), pretrained on the
#     public Jacquard samples (`public`) (the quickstart shows the hyper-parameter search; here
#     its cost went to data and epochs);
#   - `finetune_map`: the dense grasp map (GG-CNN / GR-ConvNet family: per-cell quality, angle,
#     width), trained on every trial, failures as negatives, from the same pretrained backbone;
# → the rectangle metric on the held-out objects (`evaluate`) → both models' top-1 grasps executed
# in the simulator on the held-out objects (`execute`, `execute_map`) → the report.
#
# No ImageNet weights here (these machines cannot download them), so there is no frozen-backbone
# head phase: `public` trains the whole network. `reference.yaml` is the paper's full
# configuration (ResNet-50 at 224², 5000 scenes) for bigger machines.
#
# What each stage costs on the 2-core machine (release build, measured 2026-12-21 on a cold
# workspace while three debug builds shared the CPU, so read the training figures as upper
# bounds): objects, ingest and public pretraining 22 s; sim 560 scenes in 3 min 36 s (502 kept,
# the rest rolled off the patch or out of view); label 20,080 trials in 8 min 26 s (40 trials/s);
# finetune (20 epochs) and finetune_map (early stop after 13) side by side, 30 and 25 min
# (about 50 s an epoch each without the other builds); execute 1 min 21 s, execute_map 2 min
# 20 s, execute_map_last 2 min 16 s (run after the rest); evaluate 3 s; report 8 s. Whole run:
# 43 min 35 s, and 2 min 24 s for execute_map_last with the report: about 46 minutes.
#
# What it gave (the same run; `grasp sql -w runs/mars-study --file sql/closed_loop_summary.sql`):
# on the 148 scenes of the 6 held-out objects (5 tubes and the master-chef can, which no 2F-85
# trial lifted: it is wider than the gripper opens), the grasp map's best checkpoint is right
# by the rectangle metric on 134 of 135 labelled scenes (99.3 %) and lifts the object in 134 of
# 148 executions (90.5 %, Wilson 95 % 84.7–94.3; 134 of 135 liftable ones), against 17.4 % for
# the reference's random trials on the same scenes; the regression head 83.7 % and 38.5 %. The
# best checkpoint (epoch 6) is picked on these held-out scenes; the last one (epoch 12), which
# nothing about them chose, is right on 96.3 % and lifts 132 of 148 (89.2 %, 83.2–93.2)
# (`execute_map_last`).
#
# Paths are relative to this file.
workspace: ../../runs/mars-study
stages:
  jacquard:
    kind: ingest
    description: The Jacquard sample views (4 objects, 18 views, 2172 grasps).
    params: { format: jacquard, root: ../../../shared/data/jacquard/Jacquard_Samples/Samples }
  splits:
    kind: split
    inputs: [jacquard]
    description: Object-wise 5-fold split of the public views.
    params: { scheme: object_wise, k: 5, seed: 11 }
  objects:
    kind: objects
    description: Sixteen parametric sample tubes and the YCB banana, mustard bottle, master-chef can and cracker box (V-HACD collision parts, mass, inertia, URDF).
    params:
      tubes: { count: 16 }
      seed: 11
      meshes:
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj, scale: { factor: 1.0 } }
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbMustardBottle/textured_simple_reoriented.obj, scale: { factor: 1.0 }, density_kg_m3: 400 }
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbMasterChefCan/textured_simple_reoriented.obj, scale: { factor: 1.0 }, density_kg_m3: 400 }
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbCrackerBox/textured_simple_reoriented.obj, scale: { factor: 1.0 }, density_kg_m3: 150 }
  sim:
    kind: simulate
    inputs: [objects]
    description: Mars scenes on the HiRISE DTM crop with rocks and a low sun.
    params:
      scenes: 560
      seed: 11
      physics: { gravity: mars }
      ground: { type: dem, path: ../../../shared/data/terrain/mars_hirise/examples/data/mars_dtm.npy, metres_per_px: 1.01, cell_m: 0.01, vertical_scale: 0.25 }
      rocks: { count: 6, radius_m: [0.004, 0.02] }
      # The camera points at where the object came to rest (anywhere in the middle of the view),
      # and the DEM's mirrored rim (ground.rim_m, 0.15 m by default) catches what rolls off the
      # crop: no scene is lost to the terrain.
      camera: { aim: object, aim_offset_m: 0.08 }
      lighting: { sun_elevation_deg: [10, 35] }
  label:
    kind: label
    inputs: [sim, objects]
    description: 40 Monte-Carlo trials a scene of the Robotiq 2F-85 (mapped to two pads), half reference draws, half antipodal proposals; successes and failures kept.
    params:
      sampling: { trials_per_scene: 40, sampler: mixed }
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      # The figures above were measured with the 2F-85 mapped to two pads, so this study keeps
      # that model until it is rerun with the articulated one (the default since).
      gripper_model: pads
      seed: 11
  sim_splits:
    kind: split
    inputs: [sim]
    description: Object-wise holdout of the simulated scenes (a quarter of the scenes, whole objects unseen in training).
    params: { scheme: object_wise, val_fraction: 0.25, seed: 11 }
  public:
    kind: train
    inputs: [jacquard, splits]
    description: Pretraining on the public data, the whole network (the reference's frozen-backbone head phase needs ImageNet weights).
    params: &model
      arch: resnet18
      image_size: 128
      head_hidden: 256
      angle_encoding: sin_cos
      freeze: none
      batch_size: 16
      epochs: 6
      split: { scheme: object_wise_5fold, fold: 0 }
      optimizer: { kind: adam, lr: 0.001 }
      seed: 11
  finetune:
    kind: train
    inputs: [public, sim, label, sim_splits]
    description: The reference's regression head fine-tuned on the simulated scenes from the pretrained network.
    params:
      <<: *model
      init_from: public
      split: { scheme: object_wise_holdout }
      epochs: 20
      early_stopping_patience: 6
      optimizer: { kind: adam, lr: 0.0005 }
  finetune_map:
    kind: train
    inputs: [public, sim, label, sim_splits]
    description: The dense grasp map on the same split, from the pretrained backbone, trained on every trial.
    params:
      <<: *model
      head: grasp_map
      head_hidden: 64
      init_from: public
      split: { scheme: object_wise_holdout }
      epochs: 20
      early_stopping_patience: 6
      optimizer: { kind: adam, lr: 0.001 }
  evaluate:
    kind: evaluate
    inputs: [public, finetune, finetune_map, jacquard, label]
    description: Every prediction against every ground-truth rectangle of its scene.
  execute:
    kind: execute
    inputs: [finetune, sim, objects]
    description: Closed loop, the regression model's top-1 grasps on the held-out objects executed by the simulated gripper.
    params:
      subset: val
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      gripper_model: pads
  execute_map:
    kind: execute
    inputs: [finetune_map, sim, objects]
    description: Closed loop, the grasp map's top-1 grasps on the held-out objects.
    params:
      subset: val
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      gripper_model: pads
  execute_map_last:
    kind: execute
    inputs: [finetune_map, sim, objects]
    description: The grasp map's last checkpoint, executed the same way; `best` is chosen by the held-out accuracy, `last` by nothing that saw those objects.
    params:
      subset: val
      checkpoint: last
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      gripper_model: pads
  report:
    kind: report
    inputs: [jacquard, splits, sim, label, sim_splits, public, finetune, finetune_map, evaluate, execute, execute_map, execute_map_last]
    params: { title: grasp Mars study (2-core machine) }
