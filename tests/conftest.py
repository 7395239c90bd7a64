"""Shared test setup: ``tests/`` is on ``sys.path``, so the helper modules beside this file
(``record_factory``, ``split_factory``, ``video_factory``, ``datamodule_factory``: builders of hand-made
records and datasets, no tests) import from any test folder; no test file imports another."""
