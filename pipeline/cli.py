"""The ``mcsip`` command line.

Each subcommand is a thin shell around a library call; user errors (:class:`~pipeline.errors.McsipError`)
are printed on one line and give a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

from pipeline.errors import McsipError

DEFAULT_SCENARIO = "sit_on_chair"
DEFAULT_RUNS_DIR = Path("runs")
#: A negative number as a command-line value: -1, -.5, -1e-4, -2.5E3, -inf, -nan.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors ("mcsip optimize: error: argument --max-iter: expected ..."): the
    multi-line usage block argparse prints first is replaced by a pointer to ``--help``. Subparsers inherit it.

    Negative numbers in exponent form and -inf / -nan are values, not options (``--contact-tol -1e-4`` gets the
    range check's message, not argparse's "expected one argument"); argparse itself knows only -1 and -.5."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _cmd_model(args: argparse.Namespace) -> int:
    from pipeline.artifacts import check_output_dir
    from robots import build_robot_files, robot_names

    if args.robot not in robot_names():
        from pipeline.errors import ModelError, unknown_name_message

        raise ModelError(unknown_name_message("robot", args.robot, robot_names()))
    paths = build_robot_files(args.robot, check_output_dir(Path(args.out), option="--out"),
                              rigid_ankles=args.rigid_ankles)
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from pipeline.scenario.problem_size import check_problem_size
    from pipeline.scenario.schema import load_scenario

    scenario = load_scenario(args.scenario)
    check_problem_size(scenario)               # the optimizer's problem fits in memory (its default options)
    print(scenario.summary())
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from pipeline.runner import run_pipeline

    return run_pipeline(args.scenario, runs_dir=Path(args.runs_dir), force=args.force, until=args.until)


def _stage_command(name: str):
    def run(args: argparse.Namespace) -> int:
        from pipeline.runner import run_single_stage

        return run_single_stage(name, args)

    return run


def _cmd_bench(args: argparse.Namespace) -> int:
    from pipeline.bench.registry import run_benchmarks

    options = {"scenario": args.scenario, "starts": args.starts, "seed": args.seed, "max_iter": args.max_iter,
               "time_budget": args.time_budget}
    return run_benchmarks(args.names, out=Path(args.out) if args.out else None, options=options)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``mcsip`` (every subcommand has its own ``--help``)."""
    from pipeline.bench.registry import BENCHMARKS

    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = _Parser(
        prog="mcsip",
        description="Plan and check whole-body multi-contact motions (semi-infinite programming).",
        formatter_class=fmt,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("model", help="write a robot's URDF and MJCF from its parameter file", formatter_class=fmt)
    p.add_argument("robot", help="robot name (hrp2)")
    p.add_argument("--out", default="build/hrp2", help="output directory")
    p.add_argument("--rigid-ankles", action="store_true", help="weld the ankle bushes in the MJCF")
    p.set_defaults(func=_cmd_model)

    p = sub.add_parser("check", help="load and validate a scenario, print its summary", formatter_class=fmt)
    p.add_argument("scenario", help="scenario name in scenarios/ or path to a YAML file")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("run", help="run every stage on a scenario", formatter_class=fmt)
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="scenario name or path")
    p.add_argument("--runs-dir", default=str(DEFAULT_RUNS_DIR), help="where run artifacts go")
    p.add_argument("--force", action="store_true", help="rerun stages even if up to date")
    import stages

    p.add_argument("--until", choices=stages.ORDER, default=None, metavar="STAGE",
                   help=f"stop after this stage, among {', '.join(stages.ORDER)} (default: run them all)")
    p.set_defaults(func=_cmd_run)

    for name in stages.ORDER:
        module = stages.stage_module(name)
        if module is None:
            continue
        p = sub.add_parser(name, help=module.HELP, description=module.__doc__.strip().splitlines()[0],
                           formatter_class=fmt)
        p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="scenario name in scenarios/ or path")
        p.add_argument("--runs-dir", default=str(DEFAULT_RUNS_DIR), help="where run artifacts go")
        module.add_arguments(p)
        p.set_defaults(func=_stage_command(name))

    from stages.common import nonnegative_int, positive_float, positive_int

    p = sub.add_parser("bench", help="run benchmarks, print one JSON object each", formatter_class=fmt)
    p.add_argument("names", nargs="*", metavar="NAME",
                   help=f"benchmarks to run, among {', '.join(BENCHMARKS)} (default: all)")
    p.add_argument("--out", default=None, help="also write all results to this JSON file")
    p.add_argument("--scenario", default=None, help="scenario of the solve benchmark (default: sit_on_chair)")
    p.add_argument("--starts", type=positive_int, default=None, metavar="N",
                   help="solve: the import plan and N-1 perturbed starts; reports successes, median and max "
                        "(default: 1)")
    p.add_argument("--seed", type=nonnegative_int, default=None,
                   help="solve: seed of the perturbed starts (start i uses seed + i; default: 0)")
    p.add_argument("--max-iter", type=positive_int, default=None, metavar="K",
                   help="solve: IPOPT iterations per start (default: 1000)")
    p.add_argument("--time-budget", type=positive_float("s"), default=None, metavar="S",
                   help="solve: wall-time limit per start [s] (default: 1800)")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mcsip`` console script; returns the exit code."""
    from pipeline.perf import single_threaded_blas, tune_allocator

    single_threaded_blas()                     # before build_parser imports the stages (and numpy)
    parser = build_parser()
    args = parser.parse_args(argv)
    tune_allocator()
    t0 = time.perf_counter()
    try:
        code = args.func(args)
    except McsipError as exc:
        msg = " ".join(str(exc).split("\n"))
        print(f"mcsip {args.command}: error: {msg}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"mcsip {args.command}: interrupted after {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
