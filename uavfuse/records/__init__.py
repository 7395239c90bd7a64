"""Per-frame records: the schema (:mod:`~uavfuse.records.schema`), streams joined frame by frame
(:mod:`~uavfuse.records.paired`) and a detector's inference over a split into records
(:mod:`~uavfuse.records.inference`). Imports ``data``, ``detector`` and nothing above them. pandas is
imported inside the functions that build, join, read or validate tables, so the streaming detector, which
uses the column names and a batch's record columns, starts without loading it.
"""
