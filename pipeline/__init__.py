"""mcsip core: scenario schema, artifacts, CLI and the math (B-splines, bounds, dynamics, collision)."""

from pathlib import Path

#: Repository root (the package is installed in editable mode from it).
REPO_ROOT = Path(__file__).resolve().parent.parent

#: Standard gravity [m/s^2], the value Pinocchio uses by default; every module takes it from here.
GRAVITY = 9.81
