"""Benchmark registry behind ``mcsip bench`` and ``make bench``.

Speed targets are measured here, never asserted in tests. Each benchmark prints one JSON object; ``--out``
also writes all results to one file (``make bench`` writes ``runs/bench.json``, one key per benchmark). Each
benchmark runs in a fresh process, so that neither its time nor its numbers depend on the benchmarks before it
(coal's process-wide state, see :mod:`pipeline.runner`; the allocator's and the caches' state).
"""

from __future__ import annotations

import importlib
import inspect
import json
import multiprocessing
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from pipeline.artifacts import atomic_write_json, check_output_file, read_json
from pipeline.errors import McsipError, unknown_name_message

#: name -> "module:function"; the function returns a dict of figures.
BENCHMARKS: dict[str, str] = {
    "model": "pipeline.bench.model:bench_model",
    "kernel": "pipeline.bench.kernel:bench_kernel",
    "collision": "pipeline.bench.collision:bench_collision",
    "audit": "pipeline.bench.audit:bench_audit",
    "simulate": "pipeline.bench.simulate:bench_simulate",
    "solve": "pipeline.bench.solve:bench_solve",
    "warm_start": "pipeline.bench.solve:bench_warm_start",
}


def _function(target: str):
    module, func = target.split(":")
    return getattr(importlib.import_module(module), func)


def _run_one(target: str, options: dict) -> dict:
    """Run the benchmark ``"module:function"`` with keyword ``options`` (in a child process, with the CLI's
    process settings)."""
    from pipeline.perf import single_threaded_blas, tune_allocator

    single_threaded_blas()
    tune_allocator()
    return _function(target)(**options)


def benchmark_options(names: list[str], options: dict) -> dict[str, dict]:
    """Per benchmark in ``names``, the entries of ``options`` (option name -> value, None = not given) that its
    function takes as keywords. An option given that none of them takes is an error naming those that do."""
    given = {k: v for k, v in options.items() if v is not None}
    params = {n: inspect.signature(_function(BENCHMARKS[n])).parameters for n in names}
    for k in given:
        if not any(k in p for p in params.values()):
            takers = [n for n in BENCHMARKS if k in inspect.signature(_function(BENCHMARKS[n])).parameters]
            raise McsipError(f"--{k.replace('_', '-')} does not apply to the benchmark(s) {', '.join(names)}; "
                             f"it applies to: {', '.join(takers) or 'none'}")
    return {n: {k: v for k, v in given.items() if k in params[n]} for n in names}


def run_benchmarks(names: list[str], *, out: Path | None = None, options: dict | None = None) -> int:
    """Run the named benchmarks (all if empty) with ``options`` (:func:`benchmark_options`), print one JSON line
    each, optionally save them all."""
    names = list(names) or list(BENCHMARKS)
    for n in names:
        if n not in BENCHMARKS:
            raise McsipError(unknown_name_message("benchmark", n, BENCHMARKS))
    per_bench = benchmark_options(names, options or {})
    previous: dict = {}
    if out is not None:                        # checked before the benchmarks run: they take minutes
        check_output_file(out, option="--out")
        if out.exists():
            previous = read_json(out, what="benchmark results file (--out)",
                                 hint="mcsip bench adds its results to this file: give another --out or remove it")
    results: dict[str, dict] = {}
    for n in names:
        t0 = time.perf_counter()
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            res = pool.submit(_run_one, BENCHMARKS[n], per_bench[n]).result()
        res["bench_wall_s"] = round(time.perf_counter() - t0, 3)
        results[n] = res
        print(json.dumps({n: res}), flush=True)
    if out is not None:
        previous.update(results)
        previous["_machine"] = {"python": platform.python_version(), "processor": platform.processor(),
                                "date": time.strftime("%Y-%m-%d %H:%M:%S")}
        atomic_write_json(out, previous)
        print(f"wrote {out}")
    return 0
