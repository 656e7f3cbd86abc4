"""Benchmark registry behind ``mcsip bench`` and ``make bench``.

Speed targets are measured here, never asserted in tests. Each benchmark prints one JSON object; ``--out``
also writes all results to one file (``make bench`` writes ``runs/bench.json``, one key per benchmark). Each
benchmark runs in a fresh process, so that neither its time nor its numbers depend on the benchmarks before it
(coal's process-wide state, see :mod:`pipeline.runner`; the allocator's and the caches' state).
"""

from __future__ import annotations

import importlib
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
}


def _run_one(target: str) -> dict:
    """Run the benchmark ``"module:function"`` (in a child process, with the CLI's process settings)."""
    from pipeline.perf import single_threaded_blas, tune_allocator

    single_threaded_blas()
    tune_allocator()
    module, func = target.split(":")
    return getattr(importlib.import_module(module), func)()


def run_benchmarks(names: list[str], *, out: Path | None = None) -> int:
    """Run the named benchmarks (all if empty), print one JSON line each, optionally save them all."""
    names = list(names) or list(BENCHMARKS)
    for n in names:
        if n not in BENCHMARKS:
            raise McsipError(unknown_name_message("benchmark", n, BENCHMARKS))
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
            res = pool.submit(_run_one, BENCHMARKS[n]).result()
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
