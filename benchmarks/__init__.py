"""Benchmark, profiling and study scripts, grouped by the question they answer: perf, physics,
memory and studies. Each runs by path or as `python -m benchmarks.<group>.<script>`; what they
share is benchmarks/common.py (and child_rows.py for variants in processes of their own)."""
