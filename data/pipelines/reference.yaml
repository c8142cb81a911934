# The reference study's configuration, for real results: ResNet-50 at 224×224, thousands of
# simulated Mars scenes labelled by gripper trials, the three-phase transfer-learning schedule
# (head only on public data → whole network → fine-tune on the simulated planetary data), a
# hyper-parameter search for the fine-tuning phase (`tune`: TPE over the learning rate,
# optimiser, dropout and batch size; `finetune` starts from its best trial), evaluation
# (rectangle metric and closed loop in the simulator) and a report. Run from the repository
# root, in a release build:
#
#     cargo run --release -p grasp-cli -- run data/pipelines/reference.yaml
#     cargo run --release -p grasp-cli -- status data/pipelines/reference.yaml
#
# Before you run it:
# - Point the `root:` of the ingest stages at the full datasets (Jacquard, Cornell, GraspNet-1B);
#   the paths below are the sample data beside the repository, which only checks the wiring.
# - The reference started from ImageNet weights, and phase 1 (`head`) trains the head on a
#   frozen backbone, which needs them: put torchvision's ResNet-50 ImageNet weights at
#   `weights/resnet50-imagenet.safetensors` in the repository root (resnet50-0676ba61.pth
#   converted to safetensors; or keep the .pth and change the `weights:` line of `head` to its
#   name). They cannot be downloaded by the pipeline. Until the file is there, `grasp status`
#   shows `head` and everything after it as missing, and `grasp run` stops at `head` naming
#   the file; the other stages run.
# - Cost on a 2-core machine: the simulation and labelling take hours, training days (the
#   search trains `n_trials` short fine-tuning runs); the shardable stages (simulate, label,
#   augment) split over machines with `--shard I/N`.
#
# Paths are relative to this file.
workspace: ../../runs/reference
stages:
  # ---------------------------------------------------------------- public data
  jacquard:
    kind: ingest
    params: { format: jacquard, root: ../../../shared/data/jacquard/Jacquard_Samples/Samples }
  cornell:
    kind: ingest
    params: { format: cornell, root: ../../../shared/data/cornell }
  graspnet:
    kind: ingest
    params: { format: graspnet, root: ../../../shared/data/graspnet/doc/example_data }
  public_splits:
    kind: split
    inputs: [jacquard, cornell, graspnet]
    description: Object-wise 5-fold split of the public data (unseen objects in validation).
    params: { scheme: object_wise, k: 5, seed: 2024 }

  # ---------------------------------------------------------------- simulated planetary data
  objects:
    kind: objects
    description: Parametric sample tubes and the YCB tools, with V-HACD collision parts, mass and inertia.
    params:
      tubes: { count: 40, length_m: [0.08, 0.15], diameter_m: [0.012, 0.03], wall_m: [0.001, 0.002], caps: one, density_kg_m3: 1200 }
      meshes:
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj, scale: { factor: 1.0 } }
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbMustardBottle/textured_simple_reoriented.obj, scale: { factor: 1.0 }, density_kg_m3: 400 }
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbMasterChefCan/textured_simple_reoriented.obj, scale: { factor: 1.0 }, density_kg_m3: 400 }
        - { path: ../../../shared/data/ycb/pybullet_object_models/ycb_objects/YcbCrackerBox/textured_simple_reoriented.obj, scale: { factor: 1.0 }, density_kg_m3: 150 }
      seed: 2024
  sim:
    kind: simulate
    inputs: [objects]
    description: Mars scenes on the HiRISE DTM, rocks, low sun with shadows, D435-like camera with depth noise.
    params:
      scenes: 5000
      seed: 2024
      physics: { gravity: mars }
      ground: { type: dem, path: ../../../shared/data/terrain/mars_hirise/examples/data/mars_dtm.npy, metres_per_px: 1.01, cell_m: 0.01, vertical_scale: 0.25 }
      rocks: { count: 8, radius_m: [0.004, 0.025] }
      camera: { intrinsics: d435, height_m: 0.4, tilt_deg: [0, 15], aim: object, aim_offset_m: 0.08 }
      lighting: { sun_elevation_deg: [10, 45], haze_per_m: 0.3 }
      depth_noise: { sigma_at_1m_m: 0.001 }
  label:
    kind: label
    inputs: [sim, objects]
    description: The reference's Monte-Carlo trials (10 per scene) with the Robotiq 2F-85 mapped to two pads.
    params:
      sampling: { trials_per_scene: 10 }
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
      seed: 2024
  sim_splits:
    kind: split
    inputs: [sim]
    description: Object-wise 5-fold split of the simulated scenes.
    params: { scheme: object_wise, k: 5, seed: 2024 }

  # ---------------------------------------------------------------- training, three phases
  # `&resnet50` holds the params the phases share (defined where `head` merges it); each
  # phase adds how it starts: `head` the ImageNet weights under a frozen backbone, the others
  # `init_from` the phase before (weights and init_from exclude each other).
  head:
    kind: train
    inputs: [jacquard, cornell, graspnet, public_splits]
    description: Phase 1, the head on public data over the frozen ImageNet backbone.
    params:
      <<: &resnet50
        arch: resnet50
        input: rgb
        image_size: 224
        head_hidden: 1024
        dropout: 0.2
        optimizer: { kind: sgd, lr: 0.01, momentum: 0.9, weight_decay: 0.0001 }
        batch_size: 32
        epochs: 30
        plateau: { factor: 0.1, patience: 3, min_lr: 1.0e-7 }
        early_stopping_patience: 5
        split: { scheme: object_wise_5fold, fold: 0 }
        seed: 2024
      freeze: backbone
      weights: ../../weights/resnet50-imagenet.safetensors
  full:
    kind: train
    inputs: [head, jacquard, cornell, graspnet, public_splits]
    description: Phase 2, the whole network from phase 1's best model.
    params:
      <<: *resnet50
      init_from: head
      optimizer: { kind: adam, lr: 0.0001 }
  tune:
    kind: search
    inputs: [full, sim, label, sim_splits]
    description: Hyper-parameter search for the fine-tuning phase (TPE, median pruning); resumes from its trials table.
    params:
      train:
        <<: *resnet50
        init_from: full
        optimizer: { kind: adam, lr: 0.00005 }
        epochs: 10
        early_stopping_patience: 3
        predictions: false
        tensorboard: false
      space:
        optimizer.lr: { type: log_uniform, low: 1.0e-6, high: 1.0e-3 }
        optimizer.kind: { type: categorical, choices: [adam, sgd] }
        dropout: { type: uniform, low: 0.0, high: 0.5 }
        batch_size: { type: categorical, choices: [16, 32, 64] }
      objective: { metric: accuracy, subset: val, direction: maximize, reduce: best }
      sampler: { kind: tpe, n_startup_trials: 10 }
      pruner: { kind: median, n_startup_trials: 5, n_warmup_epochs: 2 }
      n_trials: 40
      seed: 2024
  finetune:
    kind: train
    inputs: [tune, sim, label, sim_splits]
    description: Phase 3, fine-tune on the simulated planetary data from the search's best trial (itself from phase 2's best model).
    params:
      <<: *resnet50
      init_from: tune
      optimizer: { kind: adam, lr: 0.00005 }
      epochs: 20

  # ---------------------------------------------------------------- evaluation and report
  evaluate:
    kind: evaluate
    inputs: [head, full, finetune, jacquard, cornell, graspnet, label]
  execute:
    kind: execute
    inputs: [finetune, sim, objects]
    description: Closed loop, the fine-tuned model's validation predictions executed by the simulated gripper.
    params:
      subset: val
      gripper: { urdf: ../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
  report:
    kind: report
    inputs: [jacquard, cornell, graspnet, public_splits, sim, label, sim_splits, head, full, tune, finetune, evaluate, execute]
    params: { title: grasp reference study }
