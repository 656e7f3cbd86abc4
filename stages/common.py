"""Small helpers shared by the stage modules (option types, where a stage finds its input trajectory)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def bounded(kind: type = float, *, minimum: float | None = None, maximum: float | None = None,
            exclusive_minimum: bool = False, unit: str = ""):
    """An argparse ``type=``: a finite ``kind`` (float or int) in the range, else a one-line error stating it.

    The range is ``minimum`` (excluded if ``exclusive_minimum``) to ``maximum`` (included), either end open
    when None; ``unit`` (e.g. "Hz") is shown in brackets. argparse prefixes the option's name, so a bad value
    reads "argument --rate: expected a finite number > 0 and <= 10000 [Hz], got '-1'".
    """
    noun = "an integer" if kind is int else "a finite number"
    parts = []
    if minimum is not None:
        parts.append(f"{'>' if exclusive_minimum else '>='} {minimum:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    valid = " ".join([noun, " and ".join(parts)] if parts else [noun]) + (f" [{unit}]" if unit else "")

    def parse(text: str):
        try:
            x = kind(text)
        except ValueError:
            x = None
        ok = x is not None and math.isfinite(x)
        ok = ok and (minimum is None or (x > minimum if exclusive_minimum else x >= minimum))
        ok = ok and (maximum is None or x <= maximum)
        if not ok:
            raise argparse.ArgumentTypeError(f"expected {valid}, got {text!r}")
        return x

    parse.__name__ = f"{kind.__name__} ({valid})"
    return parse


def positive_float(unit: str = ""):
    """argparse type: a finite float > 0 [``unit``]."""
    return bounded(float, minimum=0, exclusive_minimum=True, unit=unit)


#: An integer >= 1.
positive_int = bounded(int, minimum=1)
#: An integer >= 0.
nonnegative_int = bounded(int, minimum=0)


def rate_type(maximum: float):
    """argparse type: a rate > 0 and <= ``maximum`` [Hz] (a bound keeps a typo from allocating terabytes)."""
    return bounded(float, minimum=0, exclusive_minimum=True, maximum=maximum, unit="Hz")


def option(ctx, name: str, default):
    """A stage option, or its default when the stage runs without it (e.g. from tests)."""
    return getattr(ctx.options, name, default)


def trajectory_path(ctx) -> Path:
    """The trajectory a stage reads: ``--plan-dir`` (a directory or the .npz itself), else the optimize stage's."""
    plan_dir = option(ctx, "plan_dir", None)
    base = Path(plan_dir) if plan_dir else ctx.input_dir("optimize")
    return base if base.suffix == ".npz" else base / "trajectory.npz"


def stage_command(ctx, stage: str) -> str:
    """The command that (re)writes ``stage``'s artifacts for this run (the scenario as a name if it is the shipped
    one, else its path; ``--runs-dir`` unless the default): the advice of an ArtifactError."""
    from pipeline.artifacts import STAGE_COMMANDS
    from pipeline.scenario.schema import SCENARIOS_DIR

    source, name = Path(ctx.scenario.source), ctx.scenario.name
    ref = name if source.resolve() == (SCENARIOS_DIR / f"{name}.yaml").resolve() else str(source)
    command = STAGE_COMMANDS.get(stage, f"mcsip {stage} {{scenario}}").format(scenario=ref)
    return command if Path(ctx.runs_dir) == Path("runs") else f"{command} --runs-dir {ctx.runs_dir}"
