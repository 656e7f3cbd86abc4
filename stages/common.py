"""Small helpers shared by the stage modules (option types, where a stage finds its input trajectory)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def positive_rate(text: str) -> float:
    """argparse type: a finite rate > 0 [Hz]."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a rate in Hz, got {text!r}") from None
    if not math.isfinite(x) or x <= 0:
        raise argparse.ArgumentTypeError(f"the rate must be a finite number > 0 [Hz], got {text!r}")
    return x


def option(ctx, name: str, default):
    """A stage option, or its default when the stage runs without it (e.g. from tests)."""
    return getattr(ctx.options, name, default)


def trajectory_path(ctx) -> Path:
    """The trajectory a stage reads: ``--plan-dir`` (a directory or the .npz itself), else the optimize stage's."""
    plan_dir = option(ctx, "plan_dir", None)
    base = Path(plan_dir) if plan_dir else ctx.input_dir("optimize")
    return base if base.suffix == ".npz" else base / "trajectory.npz"
