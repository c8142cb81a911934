# The shardable stages of a pipeline as a Kubernetes Indexed Job: pod k runs shard k of N
# (`grasp run --shard k/N` through deploy/shard.sh, which reads JOB_COMPLETION_INDEX). Then a
# plain `grasp run PIPELINE` (e.g. a second Job) merges the shards.
#
#   kubectl apply -f deploy/k8s/shards-job.yaml
#   kubectl wait --for=condition=complete job/grasp-shards --timeout=24h
#
# The image: deploy/Containerfile (`grasp` on PATH, the deploy scripts and pipeline files at
# /repo). The workspace: either an object store, named by GRASP_WORKSPACE (s3://, gs://, az://)
# with the store's credentials from a Secret (below: AWS_*), where each pod writes its shard
# without a shared volume; or a volume every pod mounts read-write (ReadWriteMany: NFS,
# CephFS, ...; drop GRASP_WORKSPACE and mount it at /repo/runs). Keep `completions`,
# `parallelism` and SHARD_COUNT equal to the shard count. Not exercised on a Kubernetes
# cluster: pipeline/cli/tests/shards.rs runs deploy/shard.sh with JOB_COMPLETION_INDEX set as the
# Job controller sets it, and pipeline/cli/tests/object_store.rs runs shard processes with
# separate caches against an S3 server.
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
            - name: GRASP_WORKSPACE
              value: s3://grasp-runs/mars-study
          envFrom:
            - secretRef: { name: grasp-s3 } # AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION (AWS_ENDPOINT off AWS)
          resources:
            requests: { cpu: "2", memory: 8Gi }
          volumeMounts:
            - { name: runs, mountPath: /repo/runs }
      volumes:
        - name: runs
          persistentVolumeClaim: { claimName: grasp-runs }
