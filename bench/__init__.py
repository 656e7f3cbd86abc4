"""Benchmarks: each module exposes ``bench_<name>() -> dict`` (figures, units in the keys)."""
