# A split bake on Kubernetes (not tested here: no cluster on this machine): the prepare Job (the
# unwrap, once), one round as an Indexed Job, the merge. Each pod runs shard JOB_COMPLETION_INDEX + 1 of $SHARDS of round $ROUND; every pod
# mounts the same volume (a ReadWriteMany claim, e.g. NFS or CephFS) holding the input and the
# output folder, whose shards/ the rounds and the merge share. Rendered and applied per round by
# tools/k8s/run.sh (envsubst fills $ROUND, $SHARDS, $IMAGE, $INPUT, $OUT, $FLAGS, $CLAIM).
# The prepare job, applied by run.sh before round 0: unwraps once and writes $OUT/shards/geometry/.
apiVersion: batch/v1
kind: Job
metadata:
  name: bake-prepare
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: prepare
          image: $IMAGE
          command: ["/bin/sh", "-c"]
          args:
            - exec bake "$INPUT" --out "$OUT" --shard-prepare $FLAGS
          volumeMounts:
            - { name: work, mountPath: /work }
      volumes:
        - name: work
          persistentVolumeClaim: { claimName: $CLAIM }
---
apiVersion: batch/v1
kind: Job
metadata:
  name: bake-round-$ROUND
spec:
  completionMode: Indexed
  completions: $SHARDS
  parallelism: $SHARDS
  # A pod that fails or is killed is run again alone (its shard is written whole or not at all).
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: $IMAGE
          command: ["/bin/sh", "-c"]
          args:
            - exec bake "$INPUT" --out "$OUT" --shard "$((JOB_COMPLETION_INDEX + 1))/$SHARDS" --round "$ROUND" $FLAGS
          volumeMounts:
            - { name: work, mountPath: /work }
      volumes:
        - name: work
          persistentVolumeClaim: { claimName: $CLAIM }
---
# The merge, applied by run.sh once the last round's Job is complete.
apiVersion: batch/v1
kind: Job
metadata:
  name: bake-merge
spec:
  backoffLimit: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: $IMAGE
          command: ["/bin/sh", "-c"]
          args:
            - exec bake "$INPUT" --out "$OUT" --merge $FLAGS
          volumeMounts:
            - { name: work, mountPath: /work }
      volumes:
        - name: work
          persistentVolumeClaim: { claimName: $CLAIM }
