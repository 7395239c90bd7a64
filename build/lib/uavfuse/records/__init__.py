"""Per-frame records: the schema (:mod:`~uavfuse.records.schema`), streams joined frame by frame
(:mod:`~uavfuse.records.paired`) and a detector's inference over a split into records
(:mod:`~uavfuse.records.inference`). Imports ``data``, ``detector`` and nothing above them.
"""
