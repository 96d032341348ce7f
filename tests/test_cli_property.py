"""Every verb of `swarm` with arbitrary arguments (hypothesis): exit 0, 1 or 2, at most
one line on stderr, never a traceback (docs/reliability.md, "Bad files"). In-process through swarm.cli.main,
with stdout and stderr captured. Verbs that would start a long-running process or
bind a socket get arguments that always carry an option no verb has, so they fail
validation before anything starts; so does deploy, which writes files."""

from __future__ import annotations

import contextlib
import io
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.cli import VERBS, main

# Verbs that may run with whatever arguments: each only reads files or prints.
RUNNABLE = ("analyze", "export", "contract", "scenarios")
BAD_OPTION = "--no-such-option-anywhere"

word = st.one_of(
    st.text(st.characters(blacklist_characters="\x00"), max_size=12),
    st.sampled_from(["--json", "--plots", "foxglove", "-1", "nan", "inf", "1e999", "9" * 5000, "a//b",
                     "tests/data/golden.mcap", "tests/data", ".", "/dev/null", "--", "-", "--speed", "--topics"]),
)


def _no_help(args: list[str]) -> list[str]:
    """Without anything argparse would read as --help (it accepts any prefix of --help)."""
    return [a for a in args if not (a.startswith("-h") or (len(a) > 2 and "--help".startswith(a)))]


def _run(argv: list[str], tmp_path) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(tmp_path)       # whatever a verb writes by relative path lands here
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:   # argparse's own exits (--help, a bad command line)
                code = e.code if isinstance(e.code, int) else 2
    finally:
        os.chdir(cwd)
    return code, err.getvalue()


def _check(argv: list[str], tmp_path) -> None:
    code, stderr = _run(argv, tmp_path)
    assert "Traceback" not in stderr, (argv, stderr)
    assert code in (0, 1, 2), (argv, code, stderr)
    assert len(stderr.strip().splitlines()) <= 1, (argv, stderr)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    here = tmp_path_factory.mktemp("cli")
    (here / "tests").symlink_to(os.path.join(os.path.dirname(__file__)))   # so "tests/data/..." is a real file
    return here


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(verb=st.sampled_from(RUNNABLE), args=st.lists(word, max_size=4))
def test_a_verb_that_only_reads_or_prints_answers_any_arguments_in_one_line(workdir, verb, args):
    _check([verb, *_no_help(args)], workdir)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(verb=st.sampled_from(sorted(set(VERBS) - set(RUNNABLE))), args=st.lists(word, max_size=4),
       where=st.integers(min_value=0, max_value=4))
def test_every_other_verb_refuses_a_bad_command_line_in_one_line(workdir, verb, args, where):
    args = [a for a in _no_help(args) if a != "--"]   # after "--", the bad option would be a positional
    args.insert(min(where, len(args)), BAD_OPTION)
    _check([verb, *args], workdir)
