"""Evaluation: trajectory errors, feasibility, the leaderboard suites and their epoch
accumulators."""
