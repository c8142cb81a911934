#!/usr/bin/env bash
# One shard of a pipeline's shardable stages (simulate, label, execute) per Slurm array task.
# The workspace must be on a filesystem every node sees (NFS, Lustre, ...): each task writes
# its shard's parts beside the others under the stage's shard folder, and a later plain run
# (deploy/slurm/merge.sbatch, submitted with a dependency on this array) merges them.
#
#   N=8
#   jid=$(sbatch --parsable --array=0-$((N - 1)) --export=ALL,PIPELINE=data/pipelines/mars-study.yaml deploy/slurm/shards.sbatch)
#   sbatch --dependency=afterok:$jid --export=ALL,PIPELINE=data/pipelines/mars-study.yaml deploy/slurm/merge.sbatch
#
# The array's size is the shard count: task i runs `grasp run --shard i/N`. GRASP (env) is the
# binary, default `grasp` on PATH (deploy/package.sh makes one to copy to the nodes);
# GRASP_ARGS (env) more `grasp run` arguments.
#
# A shard task runs the shardable stages whose inputs are committed: a stage that reads a
# sharded stage (label after simulate) waits for the merge and reports `blocked`. To shard both,
# submit one array and merge per layer: first with GRASP_ARGS="--only sim", then the whole
# pipeline (tests: pipeline/cli/tests/shards.rs runs these scripts as an array would).
#SBATCH --job-name=grasp-shard
#SBATCH --cpus-per-task=2
#SBATCH --output=grasp-shard-%A_%a.log
set -euo pipefail
: "${SLURM_ARRAY_TASK_ID:?submit as an array: sbatch --array=0-(N-1)}"
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-2}
# Slurm runs a copy of this script from its spool folder: find deploy/shard.sh from the folder
# the job was submitted in (SLURM_SUBMIT_DIR, the repository root in the commands above).
here=${GRASP_DEPLOY:-${SLURM_SUBMIT_DIR:-$(dirname "$0")/../..}/deploy}
exec bash "$here/shard.sh"
