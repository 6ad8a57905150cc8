"""The command lines' shared way to refuse input: one line on stderr, `error: ...` naming the flag
or file and the fix, exit status 2 (train.py, `python -m sac_jax.tools.play`, `python -m sac_jax.tools.plot`).

argparse's own refusals print a usage block and then the message; `Parser` turns them into the
same single line."""

from __future__ import annotations

import argparse
import contextlib
import decimal
import difflib
import io
import os
import re
import sys
from typing import NoReturn

from sac_jax.errors import INT32_MAX, ConfigError


def fail(message: str, status: int = 2) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(status)


def fail_at_once(message: str, status: int) -> NoReturn:
    """`fail` without the interpreter's shutdown, for a run stopped by the user (a second Ctrl-C).
    Its files are closed by then, but XLA's own threads can still be at work on a compile the
    signal cut short, and tearing the interpreter down under them aborts the process ("FATAL:
    exception not rethrown", status 134) after the one-line error."""
    print(f"error: {message}", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


class UsageError(Exception):
    """A command line argparse refused; the message is one line."""


# argparse's phrasings, in the words the other errors use; the flag comes first.
_PHRASES = (
    (r"argument (-[^/:]+)(?:/\S+)?: expected one argument", r"\1 needs a value"),
    (r"argument (-[^/:]+)(?:/\S+)?: expected at least one argument", r"\1 needs one or more values"),
    (r"argument (-[^/:]+)(?:/\S+)?: invalid int value: (.*)", r"\1 \2 is not an integer"),
    (r"argument (-[^/:]+)(?:/\S+)?: invalid float value: (.*)", r"\1 \2 is not a number"),
    (r"the following arguments are required: (.*)", r"missing \1"),
)


class Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises UsageError instead of printing its usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self._rephrase(message)} (see {self.prog} --help)")

    def _rephrase(self, message: str) -> str:
        unknown = re.fullmatch(r"unrecognized arguments: (.*)", message)
        if unknown:
            return self._unrecognized(unknown.group(1).split()[0])
        for pattern, replacement in _PHRASES:
            if re.fullmatch(pattern, message):
                return re.sub(pattern, replacement, message)
        return message

    def _unrecognized(self, arg: str) -> str:
        if not arg.startswith("-"):
            return f"unexpected argument {arg!r}"
        flag = arg.split("=", 1)[0]
        close = difflib.get_close_matches(flag, list(self._option_string_actions), n=1)
        return f"unrecognized flag {flag}" + (f"; did you mean {close[0]}?" if close else "")

    def parse_or_fail(self, argv: list[str] | None = None) -> argparse.Namespace:
        try:
            return self.parse_args(argv)
        except UsageError as e:
            fail(str(e))


def stop_by(stop_after: float | None, started: float) -> float | None:
    """The time.perf_counter() instant that `--stop-after SECONDS`, counted from `started`, names
    (None without the flag); a value that is not a finite number above 0 fails on one line."""
    if stop_after is None:
        return None
    if not 0 < stop_after < float("inf"):
        fail(f"--stop-after {stop_after:g}: give the seconds the run may take, above 0")
    return started + stop_after


def check_int(flag: str, value: int, low: int = 1, high: int = INT32_MAX) -> None:
    """ConfigError unless low <= value <= high."""
    if not low <= value <= high:
        raise ConfigError(f"{flag} must be an integer in [{low:,}, {high:,}], got {value}")


def check_output_file(flag: str, path: str, make_dirs: bool = False) -> None:
    """ConfigError unless a file can be written at `path`: its directory exists and is writable
    (with `make_dirs`: its nearest existing ancestor is a writable directory)."""
    if not path or path.endswith(os.sep):
        raise ConfigError(f"{flag} {path!r} is no file name; pass a path such as out/name")
    directory = os.path.dirname(os.path.abspath(path))
    if make_dirs:
        while not os.path.lexists(directory):
            directory = os.path.dirname(directory)
    if not os.path.lexists(directory):
        raise ConfigError(
            f"{flag} {path}: directory {directory} does not exist; create it or choose another path"
        )
    if not os.path.isdir(directory):
        raise ConfigError(f"{flag} {path}: {directory} is a file, not a directory; choose another path")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {path}: {directory} is not writable; choose another path")


def train_config(argv: list[str], default, prog: str, description: str | None = None):
    """The TrainConfig that `argv` (train.py's flags, each overriding one field) makes of `default`.
    `--help` prints tyro's help and exits 0; a flag or value tyro refuses fails on one line, its
    boxed message folded ('Perhaps you meant' included), naming `prog --help`."""
    import tyro

    from sac_jax.config import TrainConfig

    argv = integers_in_scientific_notation(argv)
    options = dict(default=default, args=argv, config=(tyro.conf.OmitArgPrefixes,))
    if any(arg in ("-h", "--help") for arg in argv):
        return tyro.cli(TrainConfig, description=description, **options)
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured), contextlib.redirect_stdout(captured):
            return tyro.cli(TrainConfig, **options)
    except SystemExit as e:
        if e.code in (0, None):
            sys.stdout.write(captured.getvalue())
            raise
        fail(_tyro_one_line(captured.getvalue(), prog))


def _integer_flags() -> set[str]:
    """The flags of TrainConfig (and, unprefixed, SACConfig) whose values are integers or tuples of
    them."""
    import typing

    from sac_jax.config import SACConfig, TrainConfig

    flags = set()
    for cls in (TrainConfig, SACConfig):
        for name, hint in typing.get_type_hints(cls).items():
            args = typing.get_args(hint)
            if hint is int or (int in args and float not in args) or args == (int, ...):
                flags.add("--" + name.replace("_", "-"))
    return flags


_SCIENTIFIC = re.compile(r"[+-]?\d+(\.\d*)?[eE][+-]?\d+")


def integers_in_scientific_notation(argv: list[str]) -> list[str]:
    """`argv` with each value of an integer flag written like 1e6 or 2.5e5 replaced by its digits,
    so `--total-steps 1e6` means 1,000,000 as it does in the literature's tables. A value that is
    not a whole number (1.5e0) is left for the parser to refuse."""
    integer_flags = _integer_flags()
    out, in_integer_flag = [], False
    for arg in argv:
        flag, eq, value = arg.partition("=")
        if arg.startswith("--"):
            in_integer_flag = flag in integer_flags and not eq
            if eq and flag in integer_flags:
                arg = flag + "=" + _digits(value)
        elif in_integer_flag:
            arg = _digits(arg)
        out.append(arg)
    return out


def whole_number(text: str) -> int:
    """An argparse `type` for step counts: digits, or a whole number in scientific notation (1e6)."""
    try:
        return int(_digits(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a whole number; give digits or, e.g., 1e6"
        ) from None


def _digits(value: str) -> str:
    # Decimal, not float: 1e30 becomes exactly 10**30, so a range error quotes the number typed. Past
    # 40 digits the value is left as typed (the parser refuses it), never expanded (1e999999999).
    if not _SCIENTIFIC.fullmatch(value):
        return value
    exact = decimal.Decimal(value)
    if exact.adjusted() > 40 or exact != exact.to_integral_value():
        return value
    return str(int(exact))


def _tyro_one_line(tyro_output: str, prog: str) -> str:
    """The message of tyro's boxed parse error, on one line; a value outside a flag's choices
    worded as validation words it."""
    choice = _unknown_choice(tyro_output)
    if choice:
        return choice
    lines = [line.strip(" │╭╮╰╯") for line in tyro_output.splitlines()]
    # The message is the box's first section, wrapped over as many lines as it needs: from the one
    # after the title to the first rule.
    first_section = []
    for line in lines[1:]:
        if not line.strip("─-"):
            if first_section:
                break
            continue
        first_section.append(line)
    lines = [line for line in lines if line.strip("─-")]
    message = " ".join(first_section) or (lines[0] if lines else "invalid command line")
    if "Perhaps you meant:" in lines:
        guess = lines[lines.index("Perhaps you meant:") + 1].split()[0]
        message += f"; did you mean {guess}?"
    return f"{message} (see {prog} --help)"


def _unknown_choice(tyro_output: str) -> str | None:
    from sac_jax.config import choice_flags, unknown_choice

    text = " ".join(line.strip(" │╭╮╰╯") for line in tyro_output.splitlines())
    match = re.search(r"invalid choice '([^']*)' for argument '--([\w-]+)'", text)
    kind = choice_flags().get(match.group(2)) if match else None
    return unknown_choice(match.group(2), match.group(1), kind) if kind else None
