"""Shared test setup: ``tests/`` is on ``sys.path`` (so ``record_factory`` imports from any test folder)."""
