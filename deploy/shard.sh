#!/usr/bin/env bash
# One shard of a pipeline's shardable stages, its index and count taken from the scheduler:
#   Slurm job array:          SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_COUNT (deploy/slurm/shards.sbatch)
#   Kubernetes Indexed Job:   JOB_COMPLETION_INDEX, and SHARD_COUNT = the Job's `completions`
#                             (deploy/k8s/shards-job.yaml)
#   anything else:            SHARD_INDEX, SHARD_COUNT
# Env: PIPELINE (the pipeline file, required), GRASP (the binary, default `grasp`), GRASP_ARGS
# (more `grasp run` arguments, e.g. "--only sim"). The workspace must be on storage every
# worker sees; a later plain `grasp run PIPELINE` merges the shards.
set -euo pipefail
: "${PIPELINE:?set PIPELINE to the pipeline file}"
if [[ -n "${SLURM_ARRAY_TASK_ID:-}" ]]; then
  index=$SLURM_ARRAY_TASK_ID
  count=${SLURM_ARRAY_TASK_COUNT:-$(( ${SLURM_ARRAY_TASK_MAX:?} + 1 ))}
elif [[ -n "${JOB_COMPLETION_INDEX:-}" ]]; then
  index=$JOB_COMPLETION_INDEX
  count=${SHARD_COUNT:?set SHARD_COUNT to the Indexed Job completions}
elif [[ -n "${SHARD_INDEX:-}" ]]; then
  index=$SHARD_INDEX
  count=${SHARD_COUNT:?set SHARD_COUNT}
else
  echo "deploy/shard.sh: no shard index: submit as an array (sbatch --array=0-(N-1)), an Indexed Job, or set SHARD_INDEX and SHARD_COUNT" >&2
  exit 2
fi
# shellcheck disable=SC2086 # GRASP_ARGS is a list of arguments.
exec "${GRASP:-grasp}" run "$PIPELINE" --shard "$index/$count" --quiet ${GRASP_ARGS:-}
