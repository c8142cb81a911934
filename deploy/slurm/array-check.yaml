# The small pipeline of deploy/slurm/test-array.sh, pipeline/cli/tests/shards.rs and object_store.rs:
# 4 simulated scenes labelled by 3 gripper trials each. Both stages are shardable; the script
# copies this file into a fresh folder, so `ws` is a new workspace beside the copy.
workspace: ws
stages:
  sim:
    kind: simulate
    params:
      scenes: 4
      seed: 5
      ground: { type: plane }
      rocks: null
      settle: { min_steps: 480, max_steps: 480 }
      camera: { intrinsics: { custom: { width_px: 160, height_px: 120, fx: 103.92, fy: 103.92, cx: 79.5, cy: 59.5 } } }
      lighting: { shadow_map_px: 0 }
  label:
    kind: label
    inputs: [sim]
    params: { sampling: { trials_per_scene: 3 }, seed: 2, threads: 1 }
