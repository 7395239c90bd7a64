"""The study: training orchestration (:mod:`~uavfuse.study.streams`, :mod:`~uavfuse.study.training`,
:mod:`~uavfuse.study.inference`), content-addressed artifacts, evaluation jobs, MLflow runs, sweeps and
the driver the CLI calls (:mod:`~uavfuse.study.driver`). It imports everything below it; only
``uavfuse.cli`` imports it.
"""
