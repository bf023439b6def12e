"""Agents: the VLM agent and its strategies (history, prompt, parsing) and the baselines.

They are built through the lazy tables in :mod:`plugnav.tables`; see ``docs/architecture.md``.
"""
