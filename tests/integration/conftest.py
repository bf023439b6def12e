"""Fixtures the integration tests share (the tiny checkpoints come from ``tests/conftest.py``)."""
