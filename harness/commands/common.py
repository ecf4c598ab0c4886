"""What every command shares: the one-line error, ``--debug``, "did you mean" suggestions.

A refusal is one line on stderr, ``error: <what>`` naming the file, line, field or option, and
an exit code of :mod:`harness.exitcodes`; never a traceback unless ``harness --debug`` (or
``HARNESS_DEBUG=1``) asks for one.
"""

from __future__ import annotations

import difflib
import os
import sys
import traceback
from collections.abc import Iterable, Sequence
from typing import NoReturn

import typer

from harness import exitcodes

#: Longest error line printed (the rest is cut with an ellipsis).
MAX_LINE = 600

_state = {"debug": False}


def set_debug(on: bool) -> None:
    """Show tracebacks of refused and failed commands (``harness --debug``)."""
    _state["debug"] = bool(on)


def debug() -> bool:
    """Whether tracebacks are shown (``--debug`` or ``HARNESS_DEBUG`` set to a true value)."""
    env = os.environ.get("HARNESS_DEBUG", "").strip().lower()
    return _state["debug"] or env in ("1", "true", "yes", "on")


def one_line(text: object, limit: int = MAX_LINE) -> str:
    """``text`` on one line (whitespace runs collapsed), at most ``limit`` characters, with
    every registered secret masked."""
    from harness.providers.secrets import scrub

    s = scrub(" ".join(str(text).split()))
    return s if len(s) <= limit else s[: limit - 1] + "…"


def print_error(message: object) -> None:
    """``error: <message>`` on stderr, one line; with ``--debug`` the traceback of the
    exception being handled (if any) first."""
    if debug() and sys.exc_info()[0] is not None:
        traceback.print_exc(file=sys.stderr)
    typer.echo(f"error: {one_line(message)}", err=True)


def fail(message: object, code: int = exitcodes.USAGE) -> NoReturn:
    """Print the one-line error and exit with ``code`` (default: usage / invalid input)."""
    print_error(message)
    raise typer.Exit(code)


def did_you_mean(word: str, choices: Iterable[str], n: int = 2) -> str:
    """``"; did you mean X?"`` for the closest of ``choices`` (case-insensitive), or ``""``."""
    choices = list(dict.fromkeys(choices))
    low = {c.lower(): c for c in choices}
    close = difflib.get_close_matches(word.lower(), list(low), n=n, cutoff=0.6)
    return f"; did you mean {' or '.join(low[c] for c in close)}?" if close else ""


def choice(option: str, value: str, choices: Sequence[str]) -> str:
    """``value`` as one of ``choices`` (case-insensitive), else the usage error naming
    ``option`` with a suggestion and the list."""
    for c in choices:
        if value.lower() == c.lower():
            return c
    fail(f"{option} must be one of {', '.join(choices)}, got {value!r}"
         f"{did_you_mean(value, choices)}")


#: A ``.env`` file larger than this is refused (it holds a few variables, not data).
MAX_ENV_FILE_BYTES = 1 << 20


def load_env_file(path, *, required: bool = False) -> dict[str, str]:
    """Read ``KEY=value`` lines of a ``.env`` file (python-dotenv syntax) into the environment.

    Variables already set in the environment win (they are not overwritten). Every value of at
    least 8 characters whose name does not start with ``HARNESS_`` (the harness's own settings:
    directories) is registered with the process-wide secret scrubber
    (:func:`harness.providers.secrets.register_secret`), so a key read from ``.env`` is masked
    in every cassette, cache, log and report exactly like one from the environment. A line that
    cannot be parsed is skipped with a warning naming ``file:line``.

    Args:
        path: the file (``.env`` of the working directory by default, see ``harness --help``).
        required: a missing file is an error (``--env-file``) instead of nothing to do.

    Returns:
        ``name -> value`` of the variables this call set.

    Raises:
        typer.Exit: an unreadable, binary or oversized file (usage error, one line).
    """
    import io
    from pathlib import Path

    from dotenv import dotenv_values
    from dotenv.parser import parse_stream

    from harness.providers.secrets import register_env_secrets, register_secret

    p = Path(path)
    if not p.exists():
        if required:
            fail(f"--env-file {p}: no such file")
        return {}
    try:
        if not p.is_file():
            fail(f"{p}: not a file (a .env file holds KEY=value lines)")
        if p.stat().st_size > MAX_ENV_FILE_BYTES:
            fail(f"{p}: larger than {MAX_ENV_FILE_BYTES >> 20} MiB; not a .env file")
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        fail(f"{p}: not UTF-8 text (byte {exc.start}); a .env file holds KEY=value lines")
    except OSError as exc:
        fail(f"{p}: cannot read: {exc.strerror or exc}")
    good: list[str] = []
    for b in parse_stream(io.StringIO(text)):
        if b.error:
            typer.echo(f"warning: {p}:{b.original.line}: cannot parse this line of the .env "
                       "file; skipped", err=True)
        else:
            good.append(b.original.string)
    values = dotenv_values(stream=io.StringIO("".join(good)), interpolate=True)
    loaded: dict[str, str] = {}
    for name, value in values.items():
        if value is None:
            continue
        if name not in os.environ:
            os.environ[name] = value
            loaded[name] = value
        current = os.environ[name]
        if not name.startswith("HARNESS_") and len(current) >= 8:
            register_secret(current)
    register_env_secrets()
    return loaded


def outcome_progress(dataset, model, cache_dir):
    """A context manager yielding ``progress(done, total)`` for the outcome model on the
    recorded frames of ``dataset``: a note and a progress bar on stderr when they are not in
    ``cache_dir`` yet (the computation takes minutes on a full data set), silent when cached."""
    import contextlib

    from harness.norms.metrics import RecordedOutcomes
    from harness.ui import console, progress_task

    if RecordedOutcomes.cached(dataset, model, cache_dir) or (
            cache_dir is not None and RecordedOutcomes.shipped(dataset, model)):
        return contextlib.nullcontext(lambda done, total: None)
    con = console()
    where = f"; cached in {cache_dir}" if cache_dir is not None else ""
    con.print(f"outcome model on the {int(dataset.offsets[-1]):,} recorded frames of "
              f"{dataset.name} (once per data set and model{where})", highlight=False)
    return progress_task(con, "recorded frames", unit="windows")
