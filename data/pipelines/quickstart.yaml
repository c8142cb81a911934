# The quickstart: the whole chain at small scale on the real sample data beside the repository
# (../shared/data), in a local workspace. Run from the repository root:
#
#     cargo run --release -p grasp-cli -- run data/pipelines/quickstart.yaml
#
# Paths are relative to this file. Each stage issue extends this file until it is the full
# sim → ingest → augment → train → evaluate → report chain.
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
