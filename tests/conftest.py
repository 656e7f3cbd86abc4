"""Shared test setup: offscreen rendering, and the repository on sys.path when run without install."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.perf import single_threaded_blas  # noqa: E402  (imports no numpy)

single_threaded_blas()                          # as the CLI does, before numpy loads OpenBLAS
