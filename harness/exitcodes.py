"""The exit codes of every ``harness`` command, defined once (README "Exit codes").

The same kind of outcome gives the same code whichever command meets it. Imports no stage of
the package (the library entry points in :mod:`harness.api` use the same values).
"""

from __future__ import annotations

#: Everything asked for was done.
OK = 0
#: The command ran but something it did failed: a condition of a run failed or was stopped by
#: ``--max-failures``, a check found problems (``data verify`` mismatches, ``templates validate``
#: issues, ``models check`` not ready, ``data calibrate`` misses), bad lines were skipped
#: (``parse``), or an unexpected internal error (run again with ``--debug`` for its traceback).
FAILED = 1
#: Usage or invalid input: an unknown command, option, model, strategy, template or policy; an
#: option out of range; a file or directory that is missing or unreadable; a data set, registry,
#: template or configuration that does not validate; an output directory another harness
#: process is writing (:class:`harness.locks.DirectoryLocked`) or that holds another command's
#: or configuration's output. Nothing was run (or nothing was lost).
USAGE = 2
#: ``--max-cost`` stopped the live calls; the results so far are kept (run again to resume).
BUDGET = 3
#: Interrupted (Ctrl-C); finished work is kept, the same command resumes where it can.
INTERRUPTED = 130

#: ``code -> meaning`` as documented in the README.
MEANINGS: dict[int, str] = {
    OK: "success",
    FAILED: "a run or a check failed (or an internal error)",
    USAGE: "usage error or invalid input",
    BUDGET: "budget stop (--max-cost)",
    INTERRUPTED: "interrupted",
}
