# A panel-flutter study as a Kubernetes Indexed Job: pod K runs shard K of N
# (JOB_COMPLETION_INDEX), writing /work/part-K.json to a shared volume; a pod that is
# restarted resumes its part. Then the merge Job (scripts/k8s/study-merge.yaml) puts the parts
# together. Set N in three places (completions, parallelism, SHARDS), the image, the volume
# and the study's flags (args), then:
#   kubectl apply -f scripts/k8s/study-job.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/panel-flutter-study
#   kubectl apply -f scripts/k8s/study-merge.yaml
# The image only needs the panel-flutter binary (cargo build --release) on its PATH.
apiVersion: batch/v1
kind: Job
metadata:
  name: panel-flutter-study
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: panel-flutter:latest
          env:
            - name: SHARDS
              value: "4"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec panel-flutter study run --view map --v-max 50,100,150,200,250
              --shard "$JOB_COMPLETION_INDEX/$SHARDS" --out "/work/part-$JOB_COMPLETION_INDEX.json"
          resources:
            requests:
              cpu: "2"
          volumeMounts:
            - name: work
              mountPath: /work
      volumes:
        - name: work
          persistentVolumeClaim:
            claimName: panel-flutter-work
