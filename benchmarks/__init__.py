"""Benchmark, profiling and study scripts; each runs by path or as `python -m benchmarks.<script>`."""
