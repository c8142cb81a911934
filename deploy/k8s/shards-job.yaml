# The shardable stages of a pipeline as a Kubernetes Indexed Job: pod k runs shard k of N
# (`grasp run --shard k/N` through deploy/shard.sh, which reads JOB_COMPLETION_INDEX). Then a
# plain `grasp run PIPELINE` (e.g. a second Job) merges the shards.
#
#   kubectl apply -f deploy/k8s/shards-job.yaml
#   kubectl wait --for=condition=complete job/grasp-shards --timeout=24h
#
# The image: a container with `grasp` on PATH, this repository (or at least deploy/shard.sh and
# the pipeline files) at /repo, and the workspace on a volume every pod mounts read-write
# (ReadWriteMany: NFS, CephFS, ...). Keep `completions`, `parallelism` and SHARD_COUNT equal to
# the shard count. Not exercised by the tests: pipeline/cli/tests/shards.rs runs deploy/shard.sh
# with JOB_COMPLETION_INDEX set as the Job controller sets it, without a cluster.
apiVersion: batch/v1
kind: Job
metadata:
  name: grasp-shards
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: grasp:latest
          workingDir: /repo
          command: ["bash", "deploy/shard.sh"]
          env:
            - name: PIPELINE
              value: data/pipelines/mars-study.yaml
            - name: SHARD_COUNT
              value: "8"
            - name: RAYON_NUM_THREADS
              value: "2"
          resources:
            requests: { cpu: "2", memory: 8Gi }
          volumeMounts:
            - { name: runs, mountPath: /repo/runs }
      volumes:
        - name: runs
          persistentVolumeClaim: { claimName: grasp-runs }
