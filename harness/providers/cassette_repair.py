"""Checking and repairing cassettes (``harness cassettes check`` / ``repair``; docs/providers.md,
"Damaged cassettes").

A damaged cassette is refused before any live call (:class:`~harness.providers.errors.
CassetteDamagedError`). :func:`repair_cassette` keeps its sound records (every checksum
verified), drops the rest, names each place dropped (record number, file offset, reason,
records lost), and writes the sound records as a new framed file (temp file, fsync, rename),
after saving the original beside it as ``<name>.damaged`` (``.damaged.1``, ... when taken):
nothing is deleted. Records written before checksums existed are framed on the way.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from harness.providers.cassette import cassette_files, is_record
from harness.providers.gzlog import scan_file, write_lines
from harness.providers.gzscan import Damage


@dataclass
class CassetteReport:
    """What :func:`check_cassette` / :func:`repair_cassette` found and did.

    Attributes:
        path: the compressed cassette.
        kept: sound records.
        legacy: of them, records without a checksum (written by an older release).
        dropped: the damaged places (records lost in the middle, or a torn tail).
        backup: where the original was saved (a repair that rewrote the file), else ``None``.
        plain_dropped: line numbers of unreadable lines of a legacy plain ``.jsonl`` file.
    """

    path: Path
    kept: int = 0
    legacy: int = 0
    dropped: list[Damage] = field(default_factory=list)
    backup: Path | None = None
    plain_dropped: list[int] = field(default_factory=list)

    @property
    def lost(self) -> int:
        """Records dropped (compressed segments skipped, plain lines)."""
        return sum(d.lost for d in self.dropped) + len(self.plain_dropped)

    @property
    def sound(self) -> bool:
        """Nothing to drop and nothing to frame."""
        return not self.dropped and not self.plain_dropped and not self.legacy

    def lines(self) -> list[str]:
        """The report, one line per fact (what was kept, each place dropped, the backup)."""
        out = [f"{self.path}: {self.kept} record(s) sound"
               + (f" ({self.legacy} without checksum)" if self.legacy else "")]
        for d in self.dropped:
            what = "torn tail (interrupted write)" if d.tail else d.reason
            out.append(f"  dropped: record {d.record} at offset {d.offset}: {what}; "
                       f"{d.lost} record(s)")
        for n in self.plain_dropped:
            out.append(f"  dropped: line {n} of the plain file: not a cassette record")
        if self.backup is not None:
            out.append(f"  the original is kept as {self.backup}")
        return out


def _plain(plain: Path) -> tuple[list[bytes], list[int]]:
    """Sound lines and the numbers of unreadable ones of a legacy plain cassette."""
    try:
        data = plain.read_bytes()
    except FileNotFoundError:
        return [], []
    kept: list[bytes] = []
    bad: list[int] = []
    lines = data.split(b"\n")
    for i, ln in enumerate(lines, 1):
        if not ln.strip():
            continue
        if is_record(ln):
            kept.append(ln)
        elif i < len(lines):  # (a torn last line without newline is an interrupted write)
            bad.append(i)
    return kept, bad


def check_cassette(path: str | os.PathLike[str]) -> CassetteReport:
    """Read a cassette (both files) and report, changing nothing."""
    plain, gz = cassette_files(path)
    found = scan_file(gz, check=is_record)
    kept_plain, bad_plain = _plain(plain)
    legacy = sum(1 for m in found.members for _ in range(len(m.lines) - m.framed))
    return CassetteReport(gz, kept=len(found.lines) + len(kept_plain),
                          legacy=legacy + len(kept_plain), dropped=list(found.damage),
                          plain_dropped=bad_plain)


def _backup_name(p: Path) -> Path:
    b = p.with_name(p.name + ".damaged")
    n = 1
    while b.exists():
        b = p.with_name(f"{p.name}.damaged.{n}")
        n += 1
    return b


def repair_cassette(path: str | os.PathLike[str]) -> CassetteReport:
    """Keep a cassette's sound records, drop the rest, say which (see the module docstring).

    The plain ``.jsonl`` file of an older release, if any, is folded in (its records first,
    as when it is read) and saved as a backup too. A sound, framed cassette is left as it is.
    """
    plain, gz = cassette_files(path)
    report = check_cassette(path)
    if report.sound and not plain.exists():
        return report
    found = scan_file(gz, check=is_record)
    kept_plain, _ = _plain(plain)
    lines = kept_plain + found.lines
    if gz.exists():
        report.backup = _backup_name(gz)
        shutil.copy2(gz, report.backup)
    write_lines(gz, lines)
    if plain.exists():
        plain.rename(_backup_name(plain))
    return report


__all__ = ["CassetteReport", "check_cassette", "repair_cassette"]
