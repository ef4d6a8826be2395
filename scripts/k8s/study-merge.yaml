# Merges the parts that scripts/k8s/study-job.yaml wrote (apply it once that Job is complete):
# /work/study.json is the file an unsharded `panel-flutter study run` writes. Keep SHARDS equal
# to the study Job's.
apiVersion: batch/v1
kind: Job
metadata:
  name: panel-flutter-merge
spec:
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: panel-flutter:latest
          env:
            - name: SHARDS
              value: "4"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              k=0; parts="";
              while [ "$k" -lt "$SHARDS" ]; do parts="$parts /work/part-$k.json"; k=$((k + 1)); done;
              exec panel-flutter study merge $parts --out /work/study.json
          volumeMounts:
            - name: work
              mountPath: /work
      volumes:
        - name: work
          persistentVolumeClaim:
            claimName: panel-flutter-work
