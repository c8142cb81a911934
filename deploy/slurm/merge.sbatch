#!/usr/bin/env bash
# The plain run after a shard array (deploy/slurm/shards.sbatch): merges every complete shard
# of the shardable stages (running any shard that is missing) and runs the other stages.
#SBATCH --job-name=grasp-merge
#SBATCH --cpus-per-task=2
#SBATCH --output=grasp-merge-%j.log
set -euo pipefail
: "${PIPELINE:?set PIPELINE to the pipeline file}"
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-2}
# shellcheck disable=SC2086 # GRASP_ARGS is a list of arguments (e.g. "--only sim" to merge one layer).
exec "${GRASP:-grasp}" run "$PIPELINE" --quiet ${GRASP_ARGS:-}
