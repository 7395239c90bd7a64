"""The workflow: the machinery every study runs on, named for what it does rather than for a study.

Content-addressed artifacts (:mod:`~uavfuse.workflow.artifacts`), training orchestration
(:mod:`~uavfuse.workflow.streams`, :mod:`~uavfuse.workflow.training`, ``budget``, ``throughput``), records
inference as artifacts (:mod:`~uavfuse.workflow.inference`), the dataset check (``datasets``), evaluation
jobs as MLflow runs (:mod:`~uavfuse.workflow.evaluations`), MLflow bookkeeping
(:mod:`~uavfuse.workflow.mlflow_runs`), worker processes (``workers``), Hydra sweeps and their dry run
(``sweep``, ``plan``), and a trained study's manifest and networks (``trained``, ``networks``), which
``uavfuse detect`` opens without the training framework. It imports everything below it (``records``,
``fusion``, ``evaluation``, ``stages``, ``report``, …) and nothing of ``studies`` or ``cli``.
"""
