"""Benchmarks behind ``mcsip bench`` (:mod:`pipeline.bench.registry`): each module exposes
``bench_<name>() -> dict`` (figures, units in the keys); a few are also scripts (``python -m
pipeline.bench.<name>``) and some tests take their fixtures from them (small plans, smooth motions).

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
