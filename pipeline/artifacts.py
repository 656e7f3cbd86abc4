"""Artifacts: where stages write, written atomically so an interrupted run never leaves a half file.

Layout: ``<runs_dir>/<scenario>/<stage>/`` holds a stage's outputs and its ``manifest.json`` (the content
hash of its inputs and settings, its status and wall time), which the runner uses to skip up-to-date stages.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same directory + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)                     # mkstemp makes 0600 files; artifacts are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file + rename)."""
    return atomic_write_bytes(path, text.encode())


def atomic_write_json(path: Path, obj) -> Path:
    """Write ``obj`` as indented JSON atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def atomic_write_npz(path: Path, **arrays) -> Path:
    """Write arrays to a compressed ``.npz`` atomically."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def read_npz(path: Path, required: tuple[str, ...], *, what: str, producer: str) -> dict[str, np.ndarray]:
    """All arrays of an .npz artifact, checked for the ``required`` keys.

    Raises :class:`pipeline.errors.ArtifactError` naming the file, the missing keys and ``producer`` (the
    command that writes it) when the file is absent, unreadable or not a ``what``.
    """
    from pipeline.errors import ArtifactError

    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"no {what} at {path}: run `{producer}` first")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in required if k not in z.files]
            if missing:
                raise ArtifactError(f"{path} is not a {what} (no {', '.join(missing)}); it is written by "
                                    f"`{producer}`")
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"cannot read {what} {path}: {exc}") from None


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def content_hash(*parts) -> str:
    """SHA-256 (hex, 16 chars) of files (Path) and JSON-able values, in order."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, Path):
            h.update(p.read_bytes() if p.exists() else b"<missing>")
        else:
            h.update(json.dumps(p, sort_keys=True, default=_json_default).encode())
    return h.hexdigest()[:16]


def stage_dir(runs_dir: Path, scenario: str, stage: str) -> Path:
    """``<runs_dir>/<scenario>/<stage>/`` (created)."""
    d = Path(runs_dir) / scenario / stage
    d.mkdir(parents=True, exist_ok=True)
    return d
