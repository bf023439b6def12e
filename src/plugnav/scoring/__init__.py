"""Scores of finished episodes (metrics, breakdowns, call accounting, the run summary): pure functions of records."""
