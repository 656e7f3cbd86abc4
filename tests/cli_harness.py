"""Run ``mcsip`` the way a user does and check what a bad input gets back.

Two ways to run the command line:

- :func:`run_cli` calls :func:`pipeline.cli.main` in this process (cheap: no interpreter start, the heavy
  imports are shared); an exception that escapes ``main`` fails the test, which is the "no traceback" check;
- :func:`run_cli_subprocess` starts ``python -m pipeline.cli`` with an address-space limit and a wall-clock
  timeout, for inputs that could hang or exhaust memory (hostile YAML, sizes that explode); it reports the peak
  resident memory of the child (``os.wait4``).

:func:`assert_clean_error` is the contract of the project for bad input: a non-zero exit, a short message on
stderr that names the problem (the field, option or file), no traceback, within the time and memory limits.
"""

from __future__ import annotations

import contextlib
import io
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Limits of one bad-input case (issue 16): wall time [s] and peak resident memory [bytes].
MAX_SECONDS = 10.0
MAX_RSS_BYTES = 1 << 30
#: Address-space cap of a subprocess case [bytes]: far above what a clean error needs (the imports map about
#: 1.5 GB of virtual memory), far below the machine's 24 GiB, so a runaway allocation fails instead of swapping.
SUBPROCESS_ADDRESS_SPACE = 6 << 30
#: At most this many lines on stderr for one error.
MAX_ERROR_LINES = 3


@dataclass
class CliResult:
    """Exit code, captured output, wall time [s] and, for a subprocess, its peak RSS [bytes] (else None)."""

    code: int
    stdout: str
    stderr: str
    seconds: float
    max_rss_bytes: int | None = None


def run_cli(argv: list[str], *, cwd: Path | None = None) -> CliResult:
    """Run ``mcsip argv`` in this process; argparse's exits become exit codes."""
    from pipeline.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = Path.cwd()
    t0 = time.perf_counter()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in argv])
            except SystemExit as exc:            # argparse: usage errors exit 2, --help exits 0
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        os.chdir(old)
    return CliResult(int(code), out.getvalue(), err.getvalue(), time.perf_counter() - t0)


def run_cli_subprocess(argv: list[str], *, cwd: Path | None = None, timeout: float = 60.0,
                       env: dict | None = None) -> CliResult:
    """Run ``python -m pipeline.cli argv`` in a child process capped at :data:`SUBPROCESS_ADDRESS_SPACE`.

    A child still running after ``timeout`` [s] is killed and the result has code -9 (a hang)."""

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (SUBPROCESS_ADDRESS_SPACE, SUBPROCESS_ADDRESS_SPACE))

    full_env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    full_env.update(env or {})
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", *map(str, argv)], cwd=cwd or REPO,
                                stdout=out, stderr=err, stdin=subprocess.DEVNULL, preexec_fn=limit, env=full_env)
        code, rss = None, None
        while code is None:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)   # this child's own rusage (peak RSS)
            if pid:
                code, rss = os.waitstatus_to_exitcode(status), usage.ru_maxrss * 1024
                proc.returncode = code
            elif time.perf_counter() - t0 > timeout:
                proc.kill()
                proc.wait()
                code = -9
            else:
                time.sleep(0.02)
        seconds = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    if code == -9:
        stderr += f"\n<killed after {timeout} s>"
    return CliResult(code, stdout, stderr, seconds, rss)


def assert_clean_error(result: CliResult, *names: str, max_seconds: float = MAX_SECONDS) -> None:
    """The bad-input contract: exit code != 0, no traceback, at most :data:`MAX_ERROR_LINES` lines on stderr,
    each of ``names`` (case-insensitive) in the message, within ``max_seconds`` and :data:`MAX_RSS_BYTES`."""
    text = result.stderr.strip()
    where = f"exit {result.code}, {result.seconds:.1f} s, stderr:\n{result.stderr}\nstdout (tail):\n" \
            f"{result.stdout[-2000:]}"
    assert result.code != 0, f"accepted (exit 0); {where}"
    assert result.code != -9, f"hung; {where}"
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout, f"traceback; {where}"
    assert text, f"no message on stderr; {where}"
    lines = text.splitlines()
    assert len(lines) <= MAX_ERROR_LINES, f"{len(lines)} lines on stderr; {where}"
    for name in names:
        assert name.lower() in text.lower(), f"message does not name {name!r}; {where}"
    assert result.seconds < max_seconds, f"took {result.seconds:.1f} s > {max_seconds} s; {where}"
    if result.max_rss_bytes is not None:
        assert result.max_rss_bytes < MAX_RSS_BYTES, f"peak RSS {result.max_rss_bytes / 2**20:.0f} MiB; {where}"
