"""Artifacts: where stages write, written atomically so an interrupted run never leaves a half file, and read
back through one checked reader.

Layout: ``<runs_dir>/<scenario>/<stage>/`` holds a stage's outputs and its ``manifest.json`` (the content
hash of its inputs and settings, its status and wall time), which the runner uses to skip up-to-date stages.

Every stage reads its .npz and JSON inputs with :func:`read_npz` and :func:`read_json`: a missing, truncated,
foreign or damaged file is an :class:`~pipeline.errors.ArtifactError` naming the file, what is wrong with it
and the command that re-creates it (:func:`producer_command`), never a numpy or zipfile traceback. Output
paths given on the command line are checked before any work by :func:`check_output_dir` and
:func:`check_output_file` (:class:`~pipeline.errors.OutputError`).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
import zlib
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


#: Stage directory -> the command that writes it (``{scenario}``: the scenario's name), for error messages.
STAGE_COMMANDS = {
    "import": "mcsip import {scenario}",
    "optimize": "mcsip optimize {scenario}",
    "optimize-grid": "mcsip optimize {scenario} --discretization grid",
    "audit": "mcsip audit {scenario}",
    "audit-grid": "mcsip audit {scenario} --plan grid",
    "audit-import": "mcsip audit {scenario} --plan import",
    "simulate": "mcsip simulate {scenario}",
    "compare": "mcsip compare {scenario}",
}

#: The machine-readable artifacts each kind of stage directory holds (the stage modules' docstrings list them).
_STAGE_FILES = {
    "import": ("plan.npz", "trajectory.npz", "stances.npz", "summary.json"),
    "optimize": ("plan.npz", "checkpoint.npz", "trajectory.npz", "summary.json"),
    "audit": ("audit.json",),
    "simulate": ("flexible.npz", "rigid.npz", "simulate.json"),
    "compare": (),
}

#: The first bytes of an .npz (a zip archive) and of a single-array .npy file.
_ZIP_MAGIC = b"PK\x03\x04"
_NPY_MAGIC = b"\x93NUMPY"

#: What a damaged .npz raises while it is opened or an array decompressed.
_NPZ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError)


def producer_command(path: Path, default: str = "the stage that writes it") -> str:
    """The command that (re)writes the artifact ``path``, from the layout ``<runs_dir>/<scenario>/<stage>/<file>``
    (with ``--runs-dir`` unless it is the default ``runs``) when ``<file>`` is one of that stage's artifacts, else
    ``default``."""
    path = Path(path)
    stage, scenario, runs = path.parent.name, path.parent.parent.name, path.parent.parent.parent
    files = _STAGE_FILES.get(stage.partition("-")[0], ())
    if stage not in STAGE_COMMANDS or not scenario or (path.name not in files and path.name != "manifest.json"):
        return default
    command = STAGE_COMMANDS[stage].format(scenario=scenario)
    return command if runs == Path("runs") else f"{command} --runs-dir {runs}"


def broken_artifact(what: str, path: Path, problem: str, *, producer: str | None = None,
                    hint: str | None = None):
    """The :class:`~pipeline.errors.ArtifactError` of a damaged artifact: "<what> <path> <problem>: rerun
    `<producer>` to re-create it" (``producer`` default: :func:`producer_command` of the path), or "...: <hint>"."""
    from pipeline.errors import ArtifactError

    if hint is None:
        hint = f"rerun {_command(path, producer)} to re-create it"
    return ArtifactError(f"{what} {path} {problem}: {hint}")


def _missing(what: str, path: Path, producer: str | None):
    from pipeline.errors import ArtifactError

    return ArtifactError(f"no {what} at {path}: run {_command(path, producer)} first")


def _command(path: Path, producer: str | None) -> str:
    """``producer`` (default: :func:`producer_command` of ``path``), in backquotes if it is a command line."""
    command = producer or producer_command(path)
    return f"`{command}`" if command.startswith("mcsip ") else command


def read_npz(path: Path, required: tuple[str, ...] = (), *, what: str, producer: str | None = None
             ) -> dict[str, np.ndarray]:
    """All arrays of the .npz artifact ``path`` (a ``what``: "plan", "trajectory", ...), checked for the
    ``required`` keys: the one reader of every stage's .npz inputs.

    Raises :class:`pipeline.errors.ArtifactError` naming the file, what is wrong with it (missing, a directory,
    empty, not an .npz archive, truncated or corrupt, pickled objects, keys missing) and ``producer``, the command
    that writes it (default: :func:`producer_command` of the path).
    """
    path = Path(path)

    def broken(problem):
        return broken_artifact(what, path, problem, producer=producer)

    if not path.exists():
        raise _missing(what, path, producer)
    if path.is_dir():
        raise broken("is a directory, not an .npz file")
    try:
        with open(path, "rb") as f:
            head = f.read(len(_NPY_MAGIC))
    except OSError as exc:
        raise broken(f"cannot be read ({exc.strerror})") from None
    if not head.startswith(_ZIP_MAGIC):
        raise broken("is empty" if not head else
                     "is a single .npy array, not an .npz archive" if head.startswith(_NPY_MAGIC) else
                     "is not an .npz archive (text or other data)")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in required if k not in z.files]
            if missing:
                raise broken(f"lacks {', '.join(missing)} (written by another program or version?)")
            return {k: z[k] for k in z.files}
    except _NPZ_ERRORS as exc:
        if isinstance(exc, ValueError) and "allow_pickle" in str(exc):
            raise broken("holds pickled Python objects, which mcsip never writes (not loaded)") from None
        raise broken(f"is truncated or corrupt ({type(exc).__name__}: {exc})") from None


def read_json(path: Path, required: tuple[str, ...] = (), *, what: str, producer: str | None = None,
              hint: str | None = None) -> dict:
    """The JSON object of the artifact ``path`` (a summary, a manifest, a report read as input), checked for the
    ``required`` keys: the one reader of every stage's JSON inputs.

    Raises :class:`pipeline.errors.ArtifactError` naming the file, what is wrong (missing, not text, empty,
    truncated, not valid JSON, not an object, keys missing) and ``hint`` (default: rerun ``producer``, the command
    that writes it, by default :func:`producer_command` of the path).
    """
    path = Path(path)

    def broken(problem):
        return broken_artifact(what, path, problem, producer=producer, hint=hint)

    if not path.exists():
        raise _missing(what, path, producer)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise broken("is not text (binary data), not JSON") from None
    except OSError as exc:
        raise broken(f"cannot be read ({exc.strerror})") from None
    if not text.strip():
        raise broken("is empty")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        cut = exc.pos >= len(text.rstrip()) or exc.msg.startswith("Unterminated string")   # the text ends inside
        raise broken(f"is {'truncated' if cut else 'not valid JSON'} ({exc.msg}: line {exc.lineno}, column "
                     f"{exc.colno})") from None
    if not isinstance(doc, dict):
        raise broken(f"is not a JSON object (a {type(doc).__name__})")
    missing = [k for k in required if k not in doc]
    if missing:
        raise broken(f"lacks {', '.join(missing)}")
    return doc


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
    """``<runs_dir>/<scenario>/<stage>/`` (created; :class:`~pipeline.errors.OutputError` if it cannot be)."""
    return _make_dir(Path(runs_dir) / scenario / stage, "--runs-dir", Path(runs_dir))


def _make_dir(path: Path, option: str, given: Path | None = None) -> Path:
    """Create the directory ``path`` and its parents; OutputError naming ``option`` with its value ``given``
    (default ``path``) and the file in the way."""
    from pipeline.errors import OutputError

    given = path if given is None else given
    try:
        for p in (path, *path.parents):
            if p.is_dir():
                break
            if p.exists() or p.is_symlink():
                where = "it is" if p == given else f"{p} is"
                raise OutputError(f"{option} {given}: {where} a file, not a directory")
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{option} {given}: cannot create the directory {path} ({exc.strerror})") from None
    return path


def check_output_dir(path: Path, *, option: str = "--runs-dir", given: Path | None = None) -> Path:
    """Create the output directory ``path`` (of the command-line option ``option``, whose value is ``given``,
    default ``path``) and check that a file can be written in it, before any work starts.

    Raises :class:`~pipeline.errors.OutputError` naming the option, its value and why: the path or one of its
    parents is a file, no permission, a read-only file system. Returns ``path``.
    """
    from pipeline.errors import OutputError

    path = Path(path)
    given = path if given is None else given
    _make_dir(path, option, given)
    try:
        fd, probe = tempfile.mkstemp(dir=path, prefix=".mcsip-write-test.")
    except OSError as exc:
        raise OutputError(f"{option} {given}: cannot write in {path} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)
    return path


def check_output_file(path: Path, *, option: str = "--out") -> Path:
    """Check, before any work starts, that the file ``path`` (of the option ``option``) can be written: its
    directory is created and writable (:func:`check_output_dir`), the path is not a directory, an existing file
    is writable. Raises :class:`~pipeline.errors.OutputError`; returns ``path``."""
    from pipeline.errors import OutputError

    path = Path(path)
    check_output_dir(path.parent, option=option, given=path)
    if path.is_dir():
        raise OutputError(f"{option} {path}: it is a directory, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{option} {path}: the file is not writable")
    return path
