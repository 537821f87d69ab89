"""Benchmark harness of varoffset: run with ``python benchmarks/run.py`` (see docs/performance.md)."""
