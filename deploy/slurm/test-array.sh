#!/usr/bin/env bash
# End-to-end check of the Slurm recipes under a real scheduler: starts the one-node cluster of
# deploy/slurm/local-cluster.sh, submits the shardable stages of deploy/slurm/array-check.yaml
# (simulate, then label) as real job arrays of deploy/slurm/shards.sbatch, merges with
# deploy/slurm/merge.sbatch, waits for every job, runs the same pipeline unsharded in a second
# workspace, and checks that the merged `scenes` and `grasps` tables hold exactly the rows of
# the unsharded ones (every column, as JSON lines from `grasp sql`, sorted and diffed).
#
#   deploy/slurm/test-array.sh            # as root; installs slurm-wlm and munge if missing
#
# Env: GRASP (the binary; default target/release/grasp, which must exist: no build here),
# SHARDS (array size, default 3), LAYERS (2, default: one array per shardable stage, as
# shards.sbatch's header describes: sim's array with GRASP_ARGS="--only sim", its merge, label's
# array, then merge.sbatch; 1: one array and merge.sbatch, as pipeline/cli/tests/shards.rs
# runs them: sim sharded, label run by the merge), JOB_TIMEOUT (seconds each wait may take,
# default 300), CPUS_PER_TASK (default 1, so that two tasks run at once on 2 cores), WORK (the
# folder for both workspaces and the job logs; default a new /tmp/grasp-array.* folder, kept),
# KEEP_CLUSTER=1 (leave the cluster running; by default it is stopped at the end), WORKSPACE (an
# object-store URL such as s3://bucket/prefix for the sharded run's workspace, with the store's
# AWS_* variables exported: every task and merge then reads and writes it there, each through
# its own cache under WORK; default the folder WORK/sharded/ws).
# The last line is `slurm array: merged tables match the unsharded run (N shards)` on success;
# any failed job, timeout or differing row exits non-zero.
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
GRASP=${GRASP:-$repo/target/release/grasp}
n=${SHARDS:-3}
layers=${LAYERS:-2}
job_timeout=${JOB_TIMEOUT:-300}
cpus=${CPUS_PER_TASK:-1}
t_all=$SECONDS
unset GRASP_ARGS # set per array below
if [[ -n ${WORKSPACE:-} ]]; then
  export GRASP_WORKSPACE=$WORKSPACE # every `grasp run` of the jobs (clap reads it for -w)
fi

say() { echo "test-array: $*" >&2; }
submitted=()
# On any failure the jobs still queued are cancelled, so that none is left for the next run.
fail() {
  say "FAIL: $*"
  ((${#submitted[@]} == 0)) || scancel "${submitted[@]}" 2>/dev/null || true
  exit 1
}

[[ -x $GRASP ]] || fail "no grasp binary at $GRASP (build it: cargo build --release -p grasp-cli)"
[[ $layers == 1 || $layers == 2 ]] || fail "LAYERS is 1 or 2"

# --- the cluster
t=$SECONDS
bash "$repo/deploy/slurm/local-cluster.sh" start
eval "$(bash "$repo/deploy/slurm/local-cluster.sh" env)"
t_cluster=$((SECONDS - t))
if [[ ${KEEP_CLUSTER:-0} != 1 ]]; then
  trap 'bash "$repo/deploy/slurm/local-cluster.sh" stop || true' EXIT
fi

# --- two workspaces
work=${WORK:-$(mktemp -d /tmp/grasp-array.XXXXXX)}
[[ -z ${WORKSPACE:-} ]] || export GRASP_CACHE_DIR=$work/cache
mkdir -p "$work/sharded" "$work/plain" "$work/logs"
for d in sharded plain; do
  [[ -e $work/$d/ws ]] && fail "$work/$d/ws exists: give WORK a fresh folder"
  cp "$repo/deploy/slurm/array-check.yaml" "$work/$d/pipeline.yaml"
done
"$GRASP" run --dry-run --quiet "$work/sharded/pipeline.yaml" >/dev/null 2>&1 || fail "array-check.yaml does not validate"
say "work folder $work; $n shards, $layers layer(s), $(sinfo -h -o '%D node(s) %c CPUs %T')"

# sbatch from the repository root (shards.sbatch finds deploy/shard.sh from SLURM_SUBMIT_DIR),
# the jobs running in the sharded folder, their logs in $work/logs.
# Prints the job id; the caller adds it to `submitted`.
submit() {
  (cd "$repo" && sbatch --parsable --chdir="$work/sharded" --cpus-per-task="$cpus" \
    --export="ALL,PIPELINE=$work/sharded/pipeline.yaml,GRASP=$GRASP" "$@") | cut -d';' -f1
}

# Waits until every task of job $1 has ended (at most $job_timeout s), then requires each to
# have COMPLETED with exit code 0.
wait_job() {
  local jid=$1 what=$2 t0=$SECONDS states
  while :; do
    states=$(scontrol -o show job "$jid" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | sort | uniq -c | tr -s ' ' || true)
    [[ -n $states ]] || fail "$what (job $jid): scontrol does not know it"
    if ! grep -qE 'JobState=(PENDING|RUNNING|CONFIGURING|COMPLETING|SUSPENDED|REQUEUED|RESIZING)' <<<"$states"; then
      break
    fi
    if ((SECONDS - t0 > job_timeout)); then
      fail "$what (job $jid) did not end in ${job_timeout}s:$(tr '\n' ',' <<<"$states")"
    fi
    sleep 1
  done
  local bad
  bad=$(scontrol -o show job "$jid" | grep -vE 'JobState=COMPLETED .*ExitCode=0:0' || true)
  if [[ -n $bad ]]; then
    grep -oE '\b(JobId|ArrayTaskId|JobState|Reason|ExitCode)=[^ ]*' <<<"$bad" | paste -sd' ' >&2
    tail -n 20 "$work"/logs/*-"$jid"[_.]*log >&2 2>/dev/null || true
    fail "$what (job $jid) failed (logs: $work/logs)"
  fi
  say "$what (job $jid): $(tr -d '\n' <<<"$states" | sed 's/^ //') in $((SECONDS - t0)) s"
}

# --- the arrays and merges, each job waiting for the last through a dependency
t=$SECONDS
array=(--array="0-$((n - 1))" --output="$work/logs/grasp-shard-%A_%a.log")
if [[ $layers == 2 ]]; then
  a1=$(GRASP_ARGS="--only sim" submit --job-name=grasp-shard-sim "${array[@]}" deploy/slurm/shards.sbatch)
  submitted+=("$a1")
  # The layer's merge: merge.sbatch with the same GRASP_ARGS, a plain run of `sim` alone.
  m1=$(GRASP_ARGS="--only sim" submit --job-name=grasp-merge-sim --dependency="afterok:$a1" \
    --output="$work/logs/grasp-merge-sim-%j.log" deploy/slurm/merge.sbatch)
  submitted+=("$m1")
  a2=$(submit --job-name=grasp-shard-label --dependency="afterok:$m1" "${array[@]}" deploy/slurm/shards.sbatch)
  submitted+=("$a2")
  m2=$(submit --dependency="afterok:$a2" --output="$work/logs/grasp-merge-%j.log" deploy/slurm/merge.sbatch)
  submitted+=("$m2")
  say "submitted: sim array $a1, its merge $m1, label array $a2, merge $m2"
  wait_job "$a1" "sim array"
  wait_job "$m1" "sim merge"
  wait_job "$a2" "label array"
  wait_job "$m2" "merge"
  sharded_stages="sim label"
else
  a1=$(submit "${array[@]}" deploy/slurm/shards.sbatch)
  submitted+=("$a1")
  m2=$(submit --dependency="afterok:$a1" --output="$work/logs/grasp-merge-%j.log" deploy/slurm/merge.sbatch)
  submitted+=("$m2")
  say "submitted: array $a1, merge $m2"
  wait_job "$a1" "array"
  wait_job "$m2" "merge"
  sharded_stages="sim"
fi
t_jobs=$((SECONDS - t))

# Every sharded stage was committed by merging all N shards, each shard run by an array task
# (the stage logs in the workspace name each shard and the merge).
# In a store, each process's stage logs are in its cache (and uploaded beside the tables).
if [[ -n ${WORKSPACE:-} ]]; then
  stage_logs() { cat "$GRASP_CACHE_DIR"/workspaces/*/logs/"$1"/*.log; }
else
  stage_logs() { cat "$work/sharded/ws/logs/$1/"*.log; }
fi
for s in $sharded_stages; do
  for ((i = 0; i < n; i++)); do
    stage_logs "$s" | grep -q "shard $i/$n of \`$s\`" \
      || fail "no array task ran shard $i/$n of $s"
  done
  stage_logs "$s" | grep -q "merging $n shards" || fail "stage $s was not merged from $n shards"
done
logs=$(find "$work/logs" -name 'grasp-shard-*_*.log' | wc -l)
((logs == n * layers)) || fail "$logs array task logs in $work/logs, expected $((n * layers))"
say "$logs array tasks ran under Slurm; stages merged from $n shards: $sharded_stages"

# --- the unsharded run, then the comparison
t=$SECONDS
env -u GRASP_WORKSPACE "$GRASP" run --quiet "$work/plain/pipeline.yaml" >"$work/logs/plain.log" 2>&1 \
  || { cat "$work/logs/plain.log" >&2; fail "unsharded run"; }
t_plain=$((SECONDS - t))

dump() { # workspace table-query out
  "$GRASP" sql --quiet -w "$1" --format json "SELECT * FROM $2" | LC_ALL=C sort >"$3"
}
for q in "sim scenes 4" "label grasps 12"; do
  read -r stage table rows <<<"$q"
  dump "${WORKSPACE:-$work/sharded/ws}" "$stage.$table" "$work/sharded.$table.jsonl"
  dump "$work/plain/ws" "$stage.$table" "$work/plain.$table.jsonl"
  got=$(wc -l <"$work/sharded.$table.jsonl")
  [[ $got == "$rows" ]] || fail "$table: $got rows in the merged table, expected $rows"
  if ! diff -q "$work/sharded.$table.jsonl" "$work/plain.$table.jsonl" >/dev/null; then
    diff <(cut -c1-200 "$work/sharded.$table.jsonl") <(cut -c1-200 "$work/plain.$table.jsonl") | head -20 >&2
    fail "$table: the merged rows differ from the unsharded run's ($work/{sharded,plain}.$table.jsonl)"
  fi
  say "$table: $got rows, identical (every column) to the unsharded run"
done

say "timings: cluster (install + start) ${t_cluster} s, arrays + merges ${t_jobs} s, unsharded run ${t_plain} s, whole script $((SECONDS - t_all)) s"
echo "slurm array: merged tables match the unsharded run ($n shards)"
