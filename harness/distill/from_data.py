"""Behavioural-cloning decisions from recorded games (the imitation agents of Results 2.4).

Hum. is trained on "all human keyframe decisions", H1-2 / H1-4 / H1-6 on the decisions of the
games in C1-C2 / C1-C4 / C1-C6 (Methods 4.4). Choices (docs/decisions.md, "Distillation"):

* **decision points** are the data set's keyframe candidates (:func:`harness.data.keyframes.
  extract_candidates` with the run's keyframe seed): every hold -> accelerate and hold ->
  decelerate transition of each player and one frame of every hold run longer than 1 s. These
  are the moments the open loop hands to an LLM, so human and LLM decisions are sampled alike.
  All candidates of the selected games are used (not the 1:1:1 sample, which exists to balance
  the evaluation); the candidates of a category subset are those of the full data set
  restricted to its games, so the H1-2 decisions are a subset of the Hum. ones.
* **target speed** of a human decision at frame f is the player's own recorded speed at frame
  f + 20 (1 s later; the game's terminal frame if it ends sooner): the prompts ask an LLM for
  "a target speed for the next 1 second", so a human decision gets the speed it reached over
  the same horizon.
* the **window** is the recorded states of frames f-19 .. f (left-padded with frame 0), what
  the player had seen when deciding.
"""

from __future__ import annotations

import re

import numpy as np

from harness.data.dataset import Dataset
from harness.data.games_csv import abandoned_mask
from harness.data.keyframes import KINDS, extract_candidates, keyframe_id
from harness.distill.dataset import DistillDataError, DistillDataset
from harness.game import DEFAULT_CONFIG, GameConfig, category_codes, category_names
from harness.policies.student_net import WINDOW, window_frames
from harness.types import role_name

#: Frames between a human decision and the speed taken as its target (1 s at 20 Hz).
TARGET_HORIZON = 20
#: Named category selections of the paper (Results 2.4).
CATEGORY_SETS: dict[str, str] = {"all": "all", "hum": "all", "h1-2": "C1-C2", "h1-4": "C1-C4",
                                 "h1-6": "C1-C6"}


def parse_categories(spec: str) -> tuple[str, tuple[int, ...] | None]:
    """``all`` | ``C1-C2`` | ``C1-C4`` | ``C1-C6`` (any ``Ca-Cb`` or ``Ca``, or a student name
    ``hum`` / ``h1-2`` ...) -> (canonical name, category codes 0..6 or ``None`` for all).

    Raises:
        ValueError: an unknown selection.
    """
    s = CATEGORY_SETS.get(spec.strip().lower(), spec.strip())
    if s.lower() == "all":
        return "all", None
    m = re.fullmatch(r"[cC]([1-7])(?:\s*-\s*[cC]?([1-7]))?", s)
    if not m:
        raise ValueError(f"--categories {spec!r}: expected all, C1-C2, C1-C4, C1-C6 (or any "
                         f"Ca-Cb within C1..C7)")
    a, b = int(m.group(1)), int(m.group(2) or m.group(1))
    if b < a:
        raise ValueError(f"--categories {spec!r}: empty range")
    name = f"C{a}" if a == b else f"C{a}-C{b}"
    return name, tuple(range(a - 1, b))


def dataset_from_data(ds: Dataset, categories: str = "all", *, seed: int = 0,
                      horizon: int = TARGET_HORIZON, config: GameConfig = DEFAULT_CONFIG,
                      include_abandoned: bool = False) -> DistillDataset:
    """The keyframe decisions of the games of ``categories``, with their targets.

    Args:
        ds: the recorded games.
        categories: see :func:`parse_categories`.
        seed: keyframe seed (picks the frame inside each hold run; ``harness run``'s default 0).
        horizon: frames from a decision to the speed taken as its target.
        include_abandoned: use games flagged ``abandoned`` in games.csv too (a player left:
            their remaining inputs are no decisions); excluded by default.

    Raises:
        DistillDataError: no game of the data set falls in the selection.
    """
    name, codes = parse_categories(categories)
    sim = ds.simulate(config)
    cat = category_codes(sim.outcome, sim.ped_score, sim.veh_score, config)
    chosen = np.ones(len(ds), bool) if codes is None else np.isin(cat, codes)
    abandoned = abandoned_mask(ds.meta, len(ds))
    if not include_abandoned:
        chosen &= ~abandoned
    if not chosen.any():
        raise DistillDataError(f"data set {ds.name!r}: no game in {name} "
                               f"(categories present: {sorted(set(category_names(cat)))})")
    cands = extract_candidates(ds, seed, include_abandoned=include_abandoned)
    keep = chosen[cands.game_index]
    g = cands.game_index[keep]
    f = cands.frame[keep]
    veh = cands.role[keep] == 1
    states = ds.states(config)
    off = ds.offsets
    terminal = ds.n_frames - 1
    wf = window_frames(f, WINDOW)
    windows = states[off[g][:, None] + wf]
    col = np.where(veh, 3, 1)
    cur = states[off[g] + f, col]
    tgt = states[off[g] + np.minimum(f + horizon, terminal[g]), col]
    gid = ds.game_id[g].astype(object)
    kid = np.array([keyframe_id(a, int(b), role_name(v))
                    for a, b, v in zip(gid, f, veh, strict=True)], dtype=object)
    meta = {
        "source": "data", "data_name": ds.name, "data_hash": ds.content_hash(),
        "synthetic": bool(ds.synthetic), "categories": name, "keyframe_seed": int(seed),
        "decision_points": "keyframe candidates (every hold->acc / hold->dec transition, one "
                           "frame of every hold run > 1 s) of the selected games",
        "target": f"own recorded speed {horizon} frames ({horizon * config.dt:g} s) after the "
                  "decision (the terminal frame's if the game ends sooner)",
        "n_games_selected": int(chosen.sum()),
        "n_abandoned_excluded": 0 if include_abandoned else int(abandoned.sum()),
        "kinds": {k: int(np.count_nonzero(cands.kind[keep] == i)) for i, k in enumerate(KINDS)},
    }
    return DistillDataset(windows, wf, veh, cur, tgt, gid, kid, np.zeros(g.size, np.int64),
                          np.array([KINDS[k] for k in cands.kind[keep]], dtype=object),
                          category_names(cat[g]).astype(object), meta)
