"""Benchmarks: commands that print JSON (never timed unit tests)."""
