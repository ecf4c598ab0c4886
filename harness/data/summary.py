"""Per-game results, population summary and verification of a :class:`Dataset`.

Everything is computed by re-simulating the games (:meth:`Dataset.simulate`), so real and
synthetic data are summarised by the same rules (Supp. Note 1). The chi-square tests follow
Methods 4.1: initial position and initial speed (3 levels) against outcome (ped_first,
veh_first, collision) give chi2(4); orientation (2 levels) gives chi2(2); Cramér's
V = sqrt(chi2 / (n (min(r, c) - 1))).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from harness.data.dataset import FRAME_OPTIONAL, Dataset
from harness.data.games_csv import abandoned_mask
from harness.game import (
    CATEGORY_NAMES,
    DEFAULT_CONFIG,
    LEVELS,
    OUTCOME_NAMES,
    GameConfig,
    category_codes,
)
from harness.game.conditions import ALPHA, POSITION_TABLE, SPEED_TABLE
from harness.types import OUTCOME_CLASSES

#: Outcome name of a game whose actions ran out before it ended.
UNFINISHED = "unfinished"


def outcome_names(codes) -> np.ndarray:
    """Map simulator outcome codes (-1..3) to names (``unfinished`` for RUNNING = -1)."""
    names = np.array([*OUTCOME_NAMES, UNFINISHED], dtype=object)
    return names[np.asarray(codes, dtype=np.int64)]


@dataclass(frozen=True)
class GameTable:
    """Per-game results (columnar, (N,) arrays), from re-simulation.

    Attributes:
        game_id: str ids.
        outcome: ``ped_first``, ``veh_first``, ``collision``, ``timeout`` or ``unfinished``.
        ped_score, veh_score: final scores (eq. S1).
        duration_s: terminal frame x dt, s (the last recorded frame).
        category: ``C1``..``C7`` (Results 2.3), ``none`` for timeout / unfinished games.
        terminal_frame: last recorded frame index.
        abandoned: the games flagged ``abandoned`` in games.csv (a player left mid-game).
    """

    game_id: np.ndarray
    outcome: np.ndarray
    ped_score: np.ndarray
    veh_score: np.ndarray
    duration_s: np.ndarray
    category: np.ndarray
    terminal_frame: np.ndarray
    abandoned: np.ndarray | None = None

    def rows(self) -> list[dict[str, Any]]:
        """One JSON-ready dict per game."""
        ab = self.abandoned if self.abandoned is not None else np.zeros(len(self.game_id), bool)
        return [
            {"game_id": str(g), "outcome": str(o), "ped_score": round(float(p), 6),
             "veh_score": round(float(v), 6), "duration_s": round(float(d), 6),
             "category": str(c), "abandoned": bool(a)}
            for g, o, p, v, d, c, a in zip(self.game_id, self.outcome, self.ped_score,
                                           self.veh_score, self.duration_s, self.category, ab,
                                           strict=True)
        ]


def game_table(ds: Dataset, config: GameConfig = DEFAULT_CONFIG) -> GameTable:
    """Outcome, scores, duration and category of every game (Supp. Note 1.4, Results 2.3)."""
    sim = ds.simulate(config)
    codes = np.asarray(sim.outcome, dtype=np.int64)
    cat = category_codes(codes, sim.ped_score, sim.veh_score, config)
    cat_names = np.array([*CATEGORY_NAMES, "none"], dtype=object)[cat]
    term = ds.n_frames - 1
    return GameTable(
        game_id=ds.game_id, outcome=outcome_names(codes),
        ped_score=np.asarray(sim.ped_score, float), veh_score=np.asarray(sim.veh_score, float),
        duration_s=term * config.dt, category=cat_names, terminal_frame=term,
        abandoned=abandoned_mask(ds.meta, len(ds)),
    )


# ---------------------------------------------------------------------------------------------
# conditions and contingency tests
# ---------------------------------------------------------------------------------------------


def _nearest_level(table: dict[str, tuple[float, float]], ped, veh) -> np.ndarray:
    levels = list(LEVELS)
    ped = np.asarray(ped, float)[:, None]
    veh = np.asarray(veh, float)[:, None]
    level_ped = np.array([table[lv][0] for lv in levels])[None, :]
    level_veh = np.array([table[lv][1] for lv in levels])[None, :]
    # the vehicle's offsets are alpha times the pedestrian's (Table S3): scale them back
    d = (ped - level_ped) ** 2 + ((veh - level_veh) / ALPHA) ** 2
    return np.array(levels, dtype=object)[np.argmin(d, axis=1)]


def condition_levels(ds: Dataset, factor: str) -> np.ndarray | None:
    """Level per game of ``factor`` (``position``, ``speed`` or ``orientation``).

    Position and speed come from the ``position_condition`` / ``speed_condition`` meta columns;
    where the column is absent or a value is empty, the level is the nearest Table S3 value to
    the game's initial state. Orientation comes only from the ``orientation`` column
    (``None`` if absent or all empty).
    """
    n = len(ds)
    if factor == "orientation":
        col = ds.meta.get("orientation")
        if col is None:
            return None
        col = np.array(["" if v is None else str(v) for v in col], dtype=object)
        return None if (col == "").all() else col
    if factor == "position":
        derived = _nearest_level(POSITION_TABLE, ds.ped_x0, ds.veh_y0)
        col = ds.meta.get("position_condition")
    elif factor == "speed":
        derived = _nearest_level(SPEED_TABLE, ds.ped_v0, ds.veh_v0)
        col = ds.meta.get("speed_condition")
    else:
        raise ValueError(f"unknown factor {factor!r}; expected position, speed or orientation")
    if col is None:
        return derived
    col = np.array(["" if v is None else str(v) for v in col], dtype=object)
    return np.where(col == "", derived, col) if n else col


@dataclass(frozen=True)
class ChiSquareResult:
    """A chi-square test of independence of a factor and the outcome (Methods 4.1).

    Attributes:
        factor: the factor's name.
        chi2, dof, p_value: the test (scipy.stats.chi2_contingency, no continuity correction).
        cramers_v: sqrt(chi2 / (n (min(r, c) - 1))).
        n: games in the table.
        rows, cols: level and outcome labels; ``table`` the observed counts (rows x cols).
    """

    factor: str
    chi2: float
    dof: int
    p_value: float
    cramers_v: float
    n: int
    rows: list[str]
    cols: list[str]
    table: list[list[int]]


def contingency_test(levels, outcomes, factor: str = "factor",
                     outcome_classes: tuple[str, ...] = OUTCOME_CLASSES) -> ChiSquareResult | None:
    """Chi-square test and Cramér's V of ``levels`` against ``outcomes`` (Methods 4.1).

    Games whose outcome is not in ``outcome_classes`` (timeout, unfinished) are left out;
    empty rows and columns are dropped before the test. ``None`` if fewer than two levels or
    outcomes remain.
    """
    from scipy.stats import chi2_contingency

    levels = np.asarray(levels, dtype=object)
    outcomes = np.asarray(outcomes, dtype=object)
    keep = np.isin(outcomes, list(outcome_classes))
    levels, outcomes = levels[keep], outcomes[keep]
    order = [lv for lv in LEVELS if lv in set(levels.tolist())]
    rows = order + sorted(set(levels.tolist()) - set(order))
    cols = [c for c in outcome_classes if c in set(outcomes.tolist())]
    if len(rows) < 2 or len(cols) < 2:
        return None
    table = np.zeros((len(rows), len(cols)), dtype=np.int64)
    ri = {r: i for i, r in enumerate(rows)}
    ci = {c: j for j, c in enumerate(cols)}
    np.add.at(table, ([ri[x] for x in levels.tolist()], [ci[x] for x in outcomes.tolist()]), 1)
    chi2, p, dof, _ = chi2_contingency(table, correction=False)
    n = int(table.sum())
    v = float(np.sqrt(chi2 / (n * (min(table.shape) - 1))))
    return ChiSquareResult(factor, float(chi2), int(dof), float(p), v, n, rows, cols,
                           table.tolist())


@dataclass(frozen=True)
class PopulationSummary:
    """Population statistics of a data set.

    Attributes:
        name, synthetic: from the data set (synthetic data is flagged in every report).
        n_games: games, abandoned ones included.
        n_abandoned: games flagged ``abandoned`` (a player left); every statistic below is
            over the other, complete games.
        outcome_shares, category_shares: fraction of games per outcome / category.
        duration_mean_s, duration_sd_s: mean and sample s.d. (ddof 1) of the duration, s.
        ped_score_mean, veh_score_mean: mean scores.
        tests: chi-square results by factor (``position``, ``speed``, ``orientation``), or
            ``None`` where the factor is unavailable or degenerate.
    """

    name: str
    synthetic: bool
    n_games: int
    outcome_shares: dict[str, float]
    category_shares: dict[str, float]
    duration_mean_s: float
    duration_sd_s: float
    ped_score_mean: float
    veh_score_mean: float
    tests: dict[str, ChiSquareResult | None] = field(default_factory=dict)
    n_abandoned: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def _shares(values: np.ndarray, labels) -> dict[str, float]:
    n = max(len(values), 1)
    out = {lab: float(np.count_nonzero(values == lab)) / n for lab in labels}
    for extra in sorted(set(values.tolist()) - set(labels)):
        out[str(extra)] = float(np.count_nonzero(values == extra)) / n
    return out


def population_summary(ds: Dataset, config: GameConfig = DEFAULT_CONFIG,
                       table: GameTable | None = None) -> PopulationSummary:
    """Outcome and category shares, duration, mean scores and the chi-square tests of
    Methods 4.1 (position and speed against outcome, chi2(4); orientation, chi2(2))."""
    t = table if table is not None else game_table(ds, config)
    ab = t.abandoned if t.abandoned is not None else abandoned_mask(ds.meta, len(ds))
    keep = ~ab  # abandoned games are counted, not analysed
    n = int(keep.sum())
    tests: dict[str, ChiSquareResult | None] = {}
    for factor in ("position", "speed", "orientation"):
        lv = condition_levels(ds, factor)
        tests[factor] = None if lv is None else contingency_test(lv[keep], t.outcome[keep],
                                                                 factor)
    dur = t.duration_s[keep]
    return PopulationSummary(
        name=ds.name, synthetic=bool(ds.synthetic), n_games=len(ds),
        outcome_shares=_shares(t.outcome[keep], OUTCOME_CLASSES),
        category_shares=_shares(t.category[keep], CATEGORY_NAMES),
        duration_mean_s=float(dur.mean()) if n else float("nan"),
        duration_sd_s=float(dur.std(ddof=1)) if n > 1 else float("nan"),
        ped_score_mean=float(t.ped_score[keep].mean()) if n else float("nan"),
        veh_score_mean=float(t.veh_score[keep].mean()) if n else float("nan"),
        tests=tests, n_abandoned=int(ab.sum()),
    )


# ---------------------------------------------------------------------------------------------
# verify
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Mismatch:
    """One disagreement between a game's recording and its re-simulation.

    ``what`` is ``state`` (``column``, ``frame`` of the largest difference), ``terminal_frame``,
    ``outcome``, ``ped_score`` or ``veh_score``.
    """

    game_id: str
    what: str
    recorded: Any
    simulated: Any
    frame: int | None = None
    column: str | None = None

    def __str__(self) -> str:
        where = f" frame {self.frame}" if self.frame is not None else ""
        col = f" {self.column}" if self.column else ""
        return (f"game {self.game_id}: {self.what}{col}{where}: recorded {self.recorded}, "
                f"simulated {self.simulated}")


@dataclass(frozen=True)
class VerifyReport:
    """Result of :func:`verify_dataset`; ``ok`` when there is no mismatch."""

    n_games: int
    checked: list[str]
    mismatches: list[Mismatch]

    @property
    def ok(self) -> bool:
        return not self.mismatches

    @property
    def bad_games(self) -> list[str]:
        """Ids of the games with at least one mismatch, in data order."""
        return list(dict.fromkeys(m.game_id for m in self.mismatches))


def verify_dataset(ds: Dataset, config: GameConfig = DEFAULT_CONFIG, *, tol: float = 1e-4,
                   score_tol: float = 1e-3) -> VerifyReport:
    """Re-simulate every game and compare with its recording.

    Checks, per game: recorded states (``ped_x, ped_v, veh_y, veh_v`` where present; absolute
    tolerance ``tol``), the terminal frame (the last recorded frame must be exactly where the
    simulation ends), and, where games.csv has them, ``outcome`` and ``ped_score`` /
    ``veh_score`` (tolerance ``score_tol``).
    """
    sim = ds.simulate(config)
    n = len(ds)
    mism: list[Mismatch] = []
    checked = ["terminal_frame"]
    gids = [str(g) for g in ds.game_id.tolist()]
    term = ds.n_frames - 1
    sim_term = np.asarray(sim.terminal_frame, dtype=np.int64)
    sim_out = outcome_names(sim.outcome)
    if ds.recorded:
        st = ds.states(config)
        rows_game = ds.game_of_row()
        fidx = ds.frame_index()
        for k, col in enumerate(FRAME_OPTIONAL):
            if col not in ds.recorded:
                continue
            checked.append(col)
            diff = np.abs(ds.recorded[col] - st[:, k])
            bad_rows = np.flatnonzero(diff > tol)
            if bad_rows.size == 0:
                continue
            # worst row per game
            games = rows_game[bad_rows]
            for gi in np.unique(games).tolist():
                r = bad_rows[games == gi]
                w = int(r[np.argmax(diff[r])])
                mism.append(Mismatch(gids[gi], "state", round(float(ds.recorded[col][w]), 6),
                                     round(float(st[w, k]), 6), int(fidx[w]), col))
    for i in np.flatnonzero(sim_term != term).tolist():
        s = int(sim_term[i])
        mism.append(Mismatch(gids[i], "terminal_frame", int(term[i]),
                             s if s >= 0 else "none (game still running)"))
    if "outcome" in ds.meta:
        checked.append("outcome")
        rec = np.array([str(v) for v in ds.meta["outcome"]], dtype=object)
        for i in np.flatnonzero((rec != "") & (rec != sim_out)).tolist():
            mism.append(Mismatch(gids[i], "outcome", rec[i], sim_out[i]))
    for col, simv in (("ped_score", sim.ped_score), ("veh_score", sim.veh_score)):
        if col not in ds.meta:
            continue
        checked.append(col)
        for i, raw in enumerate(ds.meta[col].tolist()):
            raw = "" if raw is None else str(raw).strip()
            if raw == "":
                continue
            try:
                v = float(raw)
            except ValueError:
                mism.append(Mismatch(gids[i], col, raw, round(float(simv[i]), 6)))
                continue
            if not abs(v - float(simv[i])) <= score_tol:
                mism.append(Mismatch(gids[i], col, v, round(float(simv[i]), 6)))
    order = {g: i for i, g in enumerate(gids)}
    mism.sort(key=lambda m: order[m.game_id])
    return VerifyReport(n, checked, mism)


__all__ = [
    "ChiSquareResult", "GameTable", "Mismatch", "PopulationSummary", "UNFINISHED",
    "VerifyReport", "condition_levels", "contingency_test", "game_table", "outcome_names",
    "population_summary", "verify_dataset",
]
