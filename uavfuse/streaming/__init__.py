"""Streaming inference (``uavfuse detect``): paired videos → detectors → fusion → gate, frame by frame.

Rooms: :mod:`~uavfuse.streaming.inputs` (what is read), :mod:`~uavfuse.streaming.reader` (paired
batches), :mod:`~uavfuse.streaming.pipeline` (the detectors and the evaluation's decision code),
:mod:`~uavfuse.streaming.annotate` (the annotated frames), :mod:`~uavfuse.streaming.run` (one run's
outputs) and :mod:`~uavfuse.streaming.detect` (the command on a trained study). Only ``detect`` opens
the trained study (``workflow.trained``, ``workflow.networks``); the other rooms import nothing of
``uavfuse.workflow``, and none imports a study.
"""
