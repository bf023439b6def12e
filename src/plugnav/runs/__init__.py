"""Workflows that drive evaluations (sweeps, the demo) and tools that work on finished runs (merging shards,
leaderboard predictions, embedded episode files)."""
