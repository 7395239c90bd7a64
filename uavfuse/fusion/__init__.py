"""The method table of the study (DESIGN.md §3): opinions per encoding, the fusion operators, dynamic
modality selection, the output gate's signal and the ranking score — one implementation, used by the
evaluation on records and by ``detect`` (and the bench, which times it) on live records. A decision
rule is one value, :class:`~uavfuse.fusion.methods.Method`. Imports ``names``, ``evidential`` and
``records``, nothing of the tracker, the workflow or the studies.
"""
