"""Checks of a loaded data set: frame structure and value ranges against the game configuration.

docs/data-format.md "Validation". Every check is vectorised over all games / frame rows and
reports the first offending row (file, line, column) as a
:class:`~harness.data.errors.DataFormatError`.
"""

from __future__ import annotations

import numpy as np

from harness.data.frames_csv import FrameColumns
from harness.data.games_csv import GamesTable
from harness.game import ACC, GameConfig

#: Largest plausible |position| on a path, m (the paper's paths span about -32 .. +5 m).
MAX_ABS_POSITION_M = 1000.0
#: Slack on recorded speeds against [v_min, v_max], m/s (states are written with 6 decimals).
SPEED_TOLERANCE = 1e-6


def frame_blocks(frames: FrameColumns, games: GamesTable, ids: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) frame row of every game, in games.csv order.

    Checks that each game's rows are contiguous, numbered 0, 1, ..., n-1, and that every game
    has rows.
    """
    f, n_rows, fgame = frames, frames.n, frames.game
    if n_rows:
        change = np.flatnonzero(fgame[1:] != fgame[:-1]) + 1
        starts = np.concatenate([[0], change]).astype(np.int64)
    else:
        starts = np.zeros(0, dtype=np.int64)
    ends = np.concatenate([starts[1:], [n_rows]]).astype(np.int64)
    block_game = fgame[starts]
    seen_block = np.full(len(ids), -1, dtype=np.int64)
    if (np.bincount(block_game, minlength=len(ids)) > 1).any():
        for b, j in enumerate(block_game.tolist()):
            if seen_block[j] >= 0:
                f.fail(int(starts[b]), "game_id",
                       f"rows of game {ids[j]!r} are not contiguous "
                       f"(its earlier rows end on line {f.line(int(ends[seen_block[j]]) - 1)})")
            seen_block[j] = b
    seen_block[block_game] = np.arange(len(block_game))
    expected = np.arange(n_rows, dtype=np.int64) - np.repeat(starts, ends - starts)
    bad = np.flatnonzero(frames.frame != expected)
    if bad.size:
        i = int(bad[0])
        got, exp = int(frames.frame[i]), int(expected[i])
        gid = ids[int(fgame[i])]
        if exp == 0:
            problem = f"frames of game {gid!r} must start at 0, got {got}"
        elif got < exp:
            problem = f"frame {got} of game {gid!r} out of order or repeated (expected {exp})"
        else:
            problem = f"gap in frames of game {gid!r}: expected frame {exp}, got {got}"
        f.fail(i, "frame", problem)
    missing = np.flatnonzero(seen_block < 0)
    if missing.size:
        j = int(missing[0])
        games.fail(j, "game_id", f"game {ids[j]!r} has no frames in {frames.path.name}")
    return starts[seen_block], ends[seen_block]


def _first(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def check_initial_states(games: GamesTable, init: dict[str, np.ndarray], config: GameConfig) -> None:
    """Initial positions plausible and before the destination; speeds within the role's range."""
    for col, role in (("ped_x0", config.ped), ("veh_y0", config.veh)):
        x = init[col]
        if (i := _first(np.abs(x) > MAX_ABS_POSITION_M)) is not None:
            games.fail(i, col, f"position {x[i]:g} m is beyond +-{MAX_ABS_POSITION_M:g} m")
        if (i := _first(x >= role.destination)) is not None:
            games.fail(i, col, f"position {x[i]:g} m is at or past the destination "
                               f"({role.destination:g} m): the game would be over before it starts")
    for col, role in (("ped_v0", config.ped), ("veh_v0", config.veh)):
        v = init[col]
        if (i := _first((v < role.v_min) | (v > role.v_max))) is not None:
            games.fail(i, col, f"speed {v[i]:g} m/s outside the role's range "
                               f"[{role.v_min:g}, {role.v_max:g}] m/s")


def check_recorded_states(frames: FrameColumns, config: GameConfig) -> None:
    """Recorded positions plausible; recorded speeds within the role's range."""
    rec = frames.recorded
    for col in ("ped_x", "veh_y"):
        if col in rec and (i := _first(np.abs(rec[col]) > MAX_ABS_POSITION_M)) is not None:
            frames.fail(i, col, f"position {rec[col][i]:g} m is beyond +-{MAX_ABS_POSITION_M:g} m")
    for col, role in (("ped_v", config.ped), ("veh_v", config.veh)):
        if col not in rec:
            continue
        v = rec[col]
        out = (v < role.v_min - SPEED_TOLERANCE) | (v > role.v_max + SPEED_TOLERANCE)
        if (i := _first(out)) is not None:
            frames.fail(i, col, f"speed {v[i]:g} m/s outside the role's range "
                                f"[{role.v_min:g}, {role.v_max:g}] m/s")


def check_game_lengths(frames: FrameColumns, games: GamesTable, ids: list[str], init: dict[str, np.ndarray],
                       starts: np.ndarray, ends: np.ndarray, config: GameConfig) -> None:
    """No game runs past the timeout; no game stands still forever.

    A game whose players both start at speed 0 and never accelerate (before its last frame,
    whose action is never applied) cannot move, so it can never end: refused.
    """
    lens = ends - starts
    if (j := _first(lens - 1 > config.max_frames)) is not None:
        frames.fail(int(starts[j]) + config.max_frames + 1, "frame",
                    f"game {ids[j]!r} runs past the timeout: more than {config.max_frames} frames "
                    f"(max_duration_s {config.max_duration_s:g} s at {config.fps} Hz)")
    standing = (init["ped_v0"] <= 0.0) & (init["veh_v0"] <= 0.0)
    if not standing.any():
        return
    accel = (frames.ped_action == ACC) | (frames.veh_action == ACC)
    last = np.zeros(frames.n, bool)
    last[ends[lens > 0] - 1] = True  # the terminal frame's action is never applied
    applied = np.concatenate([[0], np.cumsum(accel & ~last)])
    moves = applied[ends] - applied[starts] > 0
    if (j := _first(standing & ~moves)) is not None:
        games.fail(j, "ped_v0", f"game {ids[j]!r} can never end: both players start at speed 0 "
                                "and neither ever accelerates")
