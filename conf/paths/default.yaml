# Where a study reads and writes; relative to the directory uavfuse is started from (the repo under make).
root: ${oc.env:UAVFUSE_ROOT,.}
data: ${paths.root}/data
artifacts: ${paths.root}/artifacts
reports: ${paths.root}/reports
mlflow_artifacts: ${paths.root}/mlartifacts
