# MLflow (schema: uavfuse.study.training.LoggerConfig). Every stage is one run tagged seed, modality,
# stage and artifact_key (+ the tags below); a resumed stage continues its run.
enabled: true
tracking_uri: null        # null = sqlite:///<current working directory>/mlflow.db (the repository root under `make`)
experiment_name: uavfuse
tags: {}
