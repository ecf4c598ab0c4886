"""Calibration of the synthetic population against the paper's figures (docs/population.md
"Calibration", docs/decisions.md "Calibration targets").

:func:`calibration_report` computes every target statistic of a human-human data set (and,
where given, the human-robot one) with the same rules as ``harness data summary``
(:mod:`harness.data.summary`) and says which targets miss.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.data.dataset import Dataset
from harness.data.summary import condition_levels, game_table, population_summary
from harness.game import ACC as _ACC
from harness.game import DEC, DEFAULT_CONFIG, HOLD, GameConfig

#: The paper's 6,924 keyframes (Methods 4.2).
PAPER_KEYFRAMES = 6924


@dataclass(frozen=True)
class Target:
    """One calibration target: ``lo <= value <= hi`` passes."""

    name: str
    paper: str
    lo: float
    hi: float
    value: float

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.value) and self.lo <= self.value <= self.hi)

    def bounds(self) -> str:
        if np.isinf(self.hi):
            return f">= {self.lo:g}"
        if np.isinf(self.lo):
            return f"<= {self.hi:g}"
        return f"[{self.lo:g}, {self.hi:g}]"


@dataclass(frozen=True)
class CalibrationReport:
    """All targets and the raw statistics behind them."""

    targets: list[Target]
    stats: dict

    @property
    def ok(self) -> bool:
        return all(t.ok for t in self.targets)

    @property
    def misses(self) -> list[Target]:
        return [t for t in self.targets if not t.ok]


def keyframe_candidates(ds: Dataset, min_run: int = 20) -> dict[str, int]:
    """Candidate keyframes per kind over both roles (Methods 4.2).

    ``acc``: frames whose action is accelerate after a hold frame; ``dec``: decelerate after a
    hold; ``con``: hold runs longer than ``min_run`` frames (one candidate each). The terminal
    frame (action never applied) is left out.
    """
    out = {"acc": 0, "dec": 0, "con": 0}
    lens = ds.n_frames
    fidx = ds.frame_index()
    last = fidx == np.repeat(lens - 1, lens)
    for acts in (ds.ped_action, ds.veh_action):
        a = np.where(last, 127, acts.astype(np.int16))  # a sentinel breaks runs at game ends
        prev = np.concatenate([[127], a[:-1]])
        first = fidx == 0
        prev = np.where(first, 127, prev)
        out["acc"] += int(np.count_nonzero((a == _ACC) & (prev == HOLD)))
        out["dec"] += int(np.count_nonzero((a == DEC) & (prev == HOLD)))
        hold = (a == HOLD).astype(np.int8)
        # run lengths of holds
        d = np.diff(np.concatenate([[0], hold, [0]]))
        starts = np.flatnonzero(d == 1)
        ends = np.flatnonzero(d == -1)
        out["con"] += int(np.count_nonzero((ends - starts) > min_run))
    return out


def per_participant_scores(ds: Dataset, config: GameConfig = DEFAULT_CONFIG) -> dict[str, float]:
    """Mean self-score per participant id (``ped_player`` / ``veh_player``; robots left out)."""
    t = game_table(ds, config)
    ids = np.concatenate([np.asarray(ds.meta["ped_player"], dtype=object),
                          np.asarray(ds.meta["veh_player"], dtype=object)])
    sc = np.concatenate([t.ped_score, t.veh_score])
    keep = np.array([not str(i).startswith("robot") and str(i) != "" for i in ids])
    ids, sc = ids[keep], sc[keep]
    uniq, inv = np.unique(ids.astype(str), return_inverse=True)
    sums = np.bincount(inv, weights=sc)
    cnt = np.bincount(inv)
    return dict(zip(uniq.tolist(), (sums / cnt).tolist(), strict=True))


def population_stats(hh: Dataset, hr: Dataset | None = None,
                     config: GameConfig = DEFAULT_CONFIG) -> dict:
    """Every statistic the calibration targets need."""
    t = game_table(hh, config)
    s = population_summary(hh, config, table=t)
    pos, spd = s.tests.get("position"), s.tests.get("speed")
    bal = (condition_levels(hh, "position") == "balanced") & (
        condition_levels(hh, "speed") == "balanced")
    nc = bal & np.isin(t.outcome, ["ped_first", "veh_first"])
    veh_first_bal = float(np.mean(t.outcome[nc] == "veh_first")) if nc.any() else float("nan")
    hs = np.array(list(per_participant_scores(hh, config).values())) if "ped_player" in hh.meta \
        else np.array([np.nan])
    try:  # the data stage's extractor (the one `harness data keyframes` uses)
        from harness.data.keyframes import extract_candidates

        kf = {k: int(v) for k, v in extract_candidates(hh).counts().items()}
    except ImportError:  # pragma: no cover - older data stage
        kf = keyframe_candidates(hh)
    out = {
        "n_games": len(hh),
        "duration_mean_s": s.duration_mean_s, "duration_sd_s": s.duration_sd_s,
        "score_vs_human_mean": float(np.mean(hs)), "score_vs_human_sd": float(np.std(hs, ddof=1))
        if hs.size > 1 else float("nan"),
        "score_vs_human_min": float(np.min(hs)), "score_vs_human_max": float(np.max(hs)),
        "cramers_v_position": pos.cramers_v if pos else float("nan"),
        "chi2_position": pos.chi2 if pos else float("nan"),
        "cramers_v_speed": spd.cramers_v if spd else float("nan"),
        "chi2_speed": spd.chi2 if spd else float("nan"),
        "veh_first_share_balanced": veh_first_bal,
        "outcome_shares": s.outcome_shares, "category_shares": s.category_shares,
        "keyframe_candidates": kf,
        "keyframes_1to1to1": 3 * min(kf.values()),
    }
    if hr is not None and "ped_player" in hr.meta:
        rs = np.array(list(per_participant_scores(hr, config).values()))
        out["score_vs_robot_mean"] = float(np.mean(rs))
        out["score_vs_robot_sd"] = float(np.std(rs, ddof=1)) if rs.size > 1 else float("nan")
        out["hr_outcome_shares"] = population_summary(hr, config).outcome_shares
    return out


def calibration_report(hh: Dataset, hr: Dataset | None = None,
                       config: GameConfig = DEFAULT_CONFIG, loose: bool = False,
                       keyframes_target: int | None = None) -> CalibrationReport:
    """Compare a data set with the paper's figures (docs/population.md "Calibration").

    Args:
        hh: the human-human games.
        hr: the human-robot games (the robot-score target is skipped without them).
        loose: wider bounds, for a reduced population (a few groups: more sampling noise).
        keyframes_target: keyframes that must be drawable 1:1:1; by default 6,924 scaled by the
            number of games relative to 3,456.
    """
    st = population_stats(hh, hr, config)
    w = 2.0 if loose else 1.0
    kf_target = keyframes_target if keyframes_target is not None else int(
        np.ceil(PAPER_KEYFRAMES * len(hh) / 3456))
    inf = float("inf")
    tg = [
        Target("trial duration mean (s)", "6.2", 6.2 - 0.3 * w, 6.2 + 0.3 * w,
               st["duration_mean_s"]),
        Target("trial duration s.d. (s)", "1.1", 0.8 - 0.1 * (w - 1), 1.4 + 0.2 * (w - 1),
               st["duration_sd_s"]),
        Target("self-score vs humans, mean of participants", "41.5", 41.5 - 3 * w,
               41.5 + 3 * w, st["score_vs_human_mean"]),
        Target("self-score vs humans, s.d. across participants", "13.3",
               8.0 - 2 * (w - 1), inf, st["score_vs_human_sd"]),
        Target("Cramér's V, position x outcome", "0.254", 0.18 - 0.04 * (w - 1),
               0.33 + 0.05 * (w - 1), st["cramers_v_position"]),
        Target("Cramér's V, speed x outcome", "0.177", 0.12 - 0.04 * (w - 1),
               0.24 + 0.05 * (w - 1), st["cramers_v_speed"]),
        Target("V(position) - V(speed)", "0.077", 0.0 if not loose else -0.05, inf,
               st["cramers_v_position"] - st["cramers_v_speed"]),
        Target("vehicle-first share, balanced, C1-C6", "> 0.5 (Fig. 3d)", 0.5 + 1e-9, 1.0,
               st["veh_first_share_balanced"]),
    ]
    if "score_vs_robot_mean" in st:
        tg.append(Target("self-score vs robot, mean of participants", "38.7", 38.7 - 4 * w,
                         38.7 + 4 * w, st["score_vs_robot_mean"]))
    for c, share in sorted(st["category_shares"].items()):
        if c.startswith("C"):
            tg.append(Target(f"share of {c}", "> 0", 0.02 if not loose else 0.01, 1.0, share))
    tg.append(Target("keyframes drawable 1:1:1", "6,924", kf_target, inf,
                     st["keyframes_1to1to1"]))
    return CalibrationReport(tg, st)


def format_report(rep: CalibrationReport) -> list[tuple[str, str, str, str, str]]:
    """Rows (target, paper, bounds, achieved, ok) for a table."""
    rows = []
    for t in rep.targets:
        v = t.value
        txt = f"{v:.0f}" if abs(v) >= 100 else f"{v:.3f}"
        rows.append((t.name, t.paper, t.bounds(), txt, "ok" if t.ok else "MISS"))
    return rows


__all__ = [
    "CalibrationReport", "PAPER_KEYFRAMES", "Target", "calibration_report", "format_report",
    "keyframe_candidates", "per_participant_scores", "population_stats",
]
