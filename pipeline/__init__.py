"""mcsip core: scenario schema, artifacts, CLI and the math (B-splines, bounds, dynamics, collision)."""

from pathlib import Path

#: Standard gravity [m/s^2], the value Pinocchio uses by default; every module takes it from here. Defined in
#: :mod:`robots`, below pipeline, whose MJCF writer needs it too.
from robots import GRAVITY

__all__ = ["GRAVITY", "REPO_ROOT"]

#: Repository root (the package is installed in editable mode from it).
REPO_ROOT = Path(__file__).resolve().parent.parent
