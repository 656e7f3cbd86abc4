"""Bad command-line input (issue 16, families 3 and 4): numeric options out of range, output paths that cannot
be written.

Every row is one ``mcsip`` command line and the strings its error must name (the option and its valid range, or
the path and why); :func:`cli_harness.assert_clean_error` checks the rest of the contract (non-zero exit, at
most 3 lines, no traceback, fast). The commands run in this process (:func:`cli_harness.run_cli`): each error
comes before any work. The placeholders of the path rows are described in :func:`places`.
"""

from __future__ import annotations

import argparse
import os
import stat

import pytest

from cli_harness import assert_clean_error, run_cli

S = "shift_weight"

# --------------------------------------------------------------------------------------------------- family 3
#: (argv, strings the message must name): every numeric option of every subcommand, out of its range.
NUMERIC = [
    (["import", S, "--safety-factor", "-1"], ["--safety-factor", ">= 1", "'-1'"]),
    (["import", S, "--safety-factor", "0.5"], ["--safety-factor", ">= 1"]),
    (["import", S, "--safety-factor", "nan"], ["--safety-factor", "finite"]),
    (["import", S, "--acceleration-limit", "0"], ["--acceleration-limit", "> 0", "rad/s^2"]),
    (["import", S, "--acceleration-limit", "-4"], ["--acceleration-limit", "> 0"]),
    (["import", S, "--acceleration-limit", "inf"], ["--acceleration-limit", "finite"]),
    (["import", S, "--base-speed", "0"], ["--base-speed", "> 0", "m/s"]),
    (["import", S, "--min-duration", "-0.5"], ["--min-duration", "> 0", "[s]"]),
    (["import", S, "--min-duration", "half"], ["--min-duration", "'half'"]),
    (["optimize", S, "--time-budget", "-1"], ["--time-budget", "> 0", "[s]"]),
    (["optimize", S, "--time-budget", "nan"], ["--time-budget", "finite", "'nan'"]),
    (["optimize", S, "--time-budget", "0"], ["--time-budget", "> 0"]),
    (["optimize", S, "--time-budget", "-inf"], ["--time-budget", "finite", "'-inf'"]),
    (["optimize", S, "--max-iter", "-5"], ["--max-iter", "integer >= 1"]),
    (["optimize", S, "--max-iter", "0"], ["--max-iter", "integer >= 1"]),
    (["optimize", S, "--max-iter", "2.5"], ["--max-iter", "integer", "'2.5'"]),
    (["optimize", S, "--warmup-iter", "-1"], ["--warmup-iter", "integer >= 0"]),
    (["optimize", S, "--contact-tol", "-1e-4"], ["--contact-tol", "> 0", "m, rad"]),
    (["optimize", S, "--contact-tol", "0"], ["--contact-tol", "> 0"]),
    (["optimize", S, "--tol", "0"], ["--tol", "> 0"]),
    (["optimize", S, "--constr-viol-tol", "-1"], ["--constr-viol-tol", "> 0"]),
    (["audit", S, "--rate", "0"], ["--rate", "> 0", "<= 10000", "Hz"]),
    (["audit", S, "--rate", "-1"], ["--rate", "> 0"]),
    (["audit", S, "--rate", "1e9"], ["--rate", "<= 10000"]),
    (["audit", S, "--rate", "nan"], ["--rate", "finite"]),
    (["simulate", S, "--hold", "-1"], ["--hold", ">= 0", "<= 60", "[s]"]),
    (["simulate", S, "--hold", "nan"], ["--hold", "finite"]),
    (["simulate", S, "--hold", "1e9"], ["--hold", "<= 60"]),
    (["compare", S, "--rate", "0"], ["--rate", "> 0", "<= 1000"]),
    (["compare", S, "--rate", "5000"], ["--rate", "<= 1000"]),
    (["optimize-grid", S, "--time-budget", "-1"], ["--time-budget", "> 0", "[s]"]),
    (["optimize-grid", S, "--max-iter", "0"], ["--max-iter", "integer >= 1"]),
    (["optimize-grid", S, "--warmup-iter", "-1"], ["--warmup-iter", "integer >= 0"]),
    (["optimize-grid", S, "--contact-tol", "0"], ["--contact-tol", "> 0"]),
    (["optimize-grid", S, "--tol", "-1"], ["--tol", "> 0"]),
    (["optimize-grid", S, "--constr-viol-tol", "0"], ["--constr-viol-tol", "> 0"]),
    (["audit-grid", S, "--rate", "0"], ["--rate", "> 0", "<= 10000", "Hz"]),
    (["bench", "solve", "--starts", "0"], ["--starts", "integer >= 1"]),
    (["bench", "solve", "--seed", "-1"], ["--seed", "integer >= 0"]),
    (["bench", "solve", "--max-iter", "0"], ["--max-iter", "integer >= 1"]),
    (["bench", "solve", "--time-budget", "0"], ["--time-budget", "> 0", "[s]"]),
]


@pytest.mark.parametrize("argv, names", NUMERIC, ids=[" ".join(a[:1] + a[2:]) for a, _ in NUMERIC])
def test_numeric_option_out_of_range_is_one_line_naming_option_and_range(argv, names, tmp_path):
    """A numeric option outside its range stops at parse time: one line naming the option and its range."""
    result = run_cli([*argv, "--runs-dir", tmp_path / "runs"])
    assert_clean_error(result, *names)
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / "runs").exists(), "work started before the options were checked"


def _numeric_options():
    """(command, option) of every option of every subcommand whose default is a number or whose type is a range
    check (an option off by default, e.g. --time-budget)."""
    from pipeline.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command, parser in sub.choices.items():
        for action in parser._actions:
            numeric_default = isinstance(action.default, (int, float)) and not isinstance(action.default, bool)
            bounded_type = getattr(action.type, "__name__", "").startswith(("float (", "int ("))   # default None
            if numeric_default or bounded_type:
                yield command, action


def test_every_numeric_option_is_validated_and_in_the_table():
    """Every numeric option of every subcommand has a range-checking type (not bare float / int) and a row of
    NUMERIC: an option added without validation fails here."""
    covered = {(argv[0], a) for argv, _ in NUMERIC for a in argv if a.startswith("--")}
    options = list(_numeric_options())
    assert options, "no numeric option found: the parser's structure changed"
    for command, action in options:
        flag = action.option_strings[0]
        assert action.type not in (None, float, int), f"mcsip {command} {flag}: type {action.type!r} checks no range"
        assert (command, flag) in covered, f"mcsip {command} {flag}: no row in NUMERIC"


def test_a_bench_option_for_another_benchmark_is_one_line_naming_where_it_applies():
    """``mcsip bench model --starts 3``: the option belongs to the solve benchmark; refused before any benchmark
    runs, naming the option and the benchmark it applies to."""
    result = run_cli(["bench", "model", "--starts", "3"])
    assert_clean_error(result, "--starts", "does not apply", "model", "applies to: solve")
    assert '{"model"' not in result.stdout, "the benchmark ran before its options were checked"


def test_valid_numbers_are_accepted():
    """The range types accept the defaults and in-range values (ints for the iteration counts)."""
    from pipeline.cli import build_parser

    args = build_parser().parse_args(["optimize", S, "--max-iter", "5", "--warmup-iter", "0", "--time-budget",
                                      "2.5", "--contact-tol", "1e-3"])
    assert (args.max_iter, args.warmup_iter, args.time_budget, args.contact_tol) == (5, 0, 2.5, 1e-3)
    assert build_parser().parse_args(["simulate", S, "--hold", "0"]).hold == 0.0


# --------------------------------------------------------------------------------------------------- family 4
#: (argv, strings the message must name) for output paths that are a file, under a file, or a directory where a
#: file is expected.
PATHS = [
    (["import", S, "--runs-dir", "{file}"], ["--runs-dir", "{file}", "is a file"]),
    (["import", S, "--runs-dir", "{file}/sub"], ["--runs-dir", "{file} is a file"]),
    (["optimize", S, "--runs-dir", "{file}/a/b"], ["--runs-dir", "{file} is a file"]),
    (["import", S, "--runs-dir", "{blocked}"], ["--runs-dir", "{blocked}/shift_weight is a file"]),
    (["audit", S, "--runs-dir", "{file}"], ["--runs-dir", "is a file"]),
    (["simulate", S, "--runs-dir", "{file}"], ["--runs-dir", "is a file"]),
    (["compare", S, "--runs-dir", "{file}"], ["--runs-dir", "is a file"]),
    (["run", S, "--runs-dir", "{file}/runs"], ["--runs-dir", "{file} is a file"]),
    (["model", "hrp2", "--out", "{file}"], ["--out", "{file}", "is a file"]),
    (["model", "hrp2", "--out", "{file}/hrp2"], ["--out", "{file} is a file"]),
    (["bench", "model", "--out", "{dir}"], ["--out", "{dir}", "is a directory"]),
    (["bench", "model", "--out", "{file}/bench.json"], ["--out", "{file} is a file"]),
    (["bench", "model", "--out", "{file}"], ["--out", "{file}", "not valid JSON", "give another --out"]),
    (["bench", "model", "--out", "{json}"], ["--out", "{json}", "not a JSON object"]),
]


@pytest.fixture
def places(tmp_path):
    """{file}: a text file that is no JSON; {dir}: an empty directory; {json}: a JSON list; {blocked}: a runs
    directory with a file where the scenario's directory goes."""
    (tmp_path / "a_file.txt").write_text("not JSON\n")
    (tmp_path / "blocked").mkdir()
    (tmp_path / "blocked" / S).write_text("")
    (tmp_path / "a_dir").mkdir()
    (tmp_path / "list.json").write_text("[1, 2]\n")
    return {"{file}": str(tmp_path / "a_file.txt"), "{dir}": str(tmp_path / "a_dir"),
            "{json}": str(tmp_path / "list.json"), "{blocked}": str(tmp_path / "blocked")}


def _fill(text: str, places: dict) -> str:
    for key, value in places.items():
        text = text.replace(key, value)
    return text


@pytest.mark.parametrize("argv, names", PATHS, ids=[" ".join(a[:1] + a[2:]) for a, _ in PATHS])
def test_unusable_output_path_is_named_before_any_work(argv, names, places):
    """An output path that cannot be written is an error naming the option, the path and why, before any work
    (``mcsip bench --out`` runs no benchmark); the file in the way is left as it was."""
    before = {p: open(p, "rb").read() for p in (places["{file}"], places["{json}"])}
    result = run_cli([_fill(a, places) for a in argv])
    assert_clean_error(result, *(_fill(n, places) for n in names))
    assert '{"model"' not in result.stdout, "the benchmark ran before --out was checked"
    assert {p: open(p, "rb").read() for p in before} == before


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can write in any directory")
@pytest.mark.parametrize("argv", [["import", S, "--runs-dir", "{ro}/runs"], ["import", S, "--runs-dir", "{ro}"],
                                  ["model", "hrp2", "--out", "{ro}/hrp2"], ["bench", "model", "--out", "{ro}/b.json"]])
def test_output_path_in_a_read_only_directory_is_named(argv, tmp_path):
    """A directory without write permission: the error names the option and the path."""
    ro = tmp_path / "read_only"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        result = run_cli([a.replace("{ro}", str(ro)) for a in argv])
    finally:
        ro.chmod(stat.S_IRWXU)
    assert_clean_error(result, argv[-2], str(ro), "permission denied")


def test_unwritable_output_directory_is_named_even_as_root(tmp_path, monkeypatch):
    """The write probe's failure (what a read-only directory or file system gives, faked here because root may
    write anywhere) is an error naming the option, the path and the reason."""
    import errno

    import pipeline.artifacts as artifacts

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(artifacts.tempfile, "mkstemp", refuse)
    for argv, option in ((["import", S, "--runs-dir", tmp_path / "runs"], "--runs-dir"),
                         (["model", "hrp2", "--out", tmp_path / "hrp2"], "--out"),
                         (["bench", "model", "--out", tmp_path / "bench.json"], "--out")):
        assert_clean_error(run_cli(argv), option, str(tmp_path), "cannot write", "permission denied")


def test_unknown_stage_for_until_is_one_line_naming_it(tmp_path):
    """``mcsip run --until`` takes a stage name; another word stops at parse time, naming the option."""
    result = run_cli(["run", "shift_weight", "--until", "optimise", "--runs-dir", tmp_path / "runs"])
    assert_clean_error(result, "--until", "optimise", "optimize")
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("value", ["stiff", "PD", ""])
def test_unknown_replay_controller_is_one_line_naming_the_valid_ones(value, tmp_path):
    """`mcsip simulate --controller X` with X not a controller: one line naming the option, the value and the
    valid ones, before any work."""
    result = run_cli(["simulate", S, "--controller", value, "--runs-dir", tmp_path / "runs"])
    assert_clean_error(result, "--controller", repr(value), "pd", "admittance")
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / "runs").exists()
