"""Shared test setup: offscreen rendering, and the repository on sys.path when run without install."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as the CLI (pipeline.perf.single_threaded_blas)
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
