"""The inputs of an open-loop run, resolved with the project's defaults.

* data: ``--data DIR``, else the synthetic human-proxy population (generated once with seed 0
  into the user data directory and reused);
* outcome model: the shipped one unless ``--outcome-model DIR``;
* keyframes: the first N of the one seeded 1:1:1 order (Methods 4.2: 6,924);
* models: registry selectors; strategies: template ids or ``paper`` / ``ablations`` / ``all``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from harness.data.dataset import Dataset
from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.rollout import PAPER_CADENCE, Cadence, OpenLoopData, keyframe_batch
from harness.paths import data_dir

DEFAULT_SYNTH_SEED = 0
DEFAULT_RECORD_MODE = "new_episodes"  # replay what is recorded, record what is new


def default_data_path(seed: int = DEFAULT_SYNTH_SEED) -> Path:
    """Directory of the default synthetic population's human-human games (named by the
    generator's version, so a changed generator never reuses stale games)."""
    from harness.population.protocol import GENERATOR_VERSION

    return data_dir() / f"synthetic-{GENERATOR_VERSION}-seed{seed}" / "human-human"


def ensure_default_data(seed: int = DEFAULT_SYNTH_SEED,
                        progress: Callable[[int, int], None] | None = None) -> Path:
    """Generate the default synthetic population once (both data sets) and return the
    human-human directory."""
    path = default_data_path(seed)
    if (path / "frames.csv").exists() and (path / "games.csv").exists():
        return path
    from harness.data.io import write_dataset
    from harness.population.protocol import generate_population

    pop = generate_population(seed=seed, progress=progress)
    root = path.parent
    tmp = root.with_name(root.name + f".tmp{os.getpid()}")
    write_dataset(pop.human_human, tmp / "human-human")
    write_dataset(pop.human_robot, tmp / "human-robot")
    root.parent.mkdir(parents=True, exist_ok=True)
    if root.exists():  # another process finished first
        import shutil

        shutil.rmtree(tmp)
    else:
        os.replace(tmp, root)
    return path


def make_predictor(model, *, batch_invariant: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """Outcome-model predictor on (B, 20, 4) state windows -> (B, 3), temperature applied.

    Args:
        batch_invariant: pad small forward passes
            (:data:`~harness.norms.outcome_model.INVARIANT_BATCH`) so that a window's
            probabilities do not depend on the batch it is scored in: the open loop's results
            are then the same however keyframes are chunked, sharded or spread over workers.
            ``False`` for single-window callers that never compare batches (RL rewards): a
            padded single window costs about 9x an unpadded one.
    """
    from harness.norms.features import state_features
    from harness.norms.outcome_model import INVARIANT_BATCH

    pad = INVARIANT_BATCH if batch_invariant else 0

    def predict(windows: np.ndarray) -> np.ndarray:
        return model.predict_windows(state_features(windows), min_batch=pad)

    return predict


def prepare_data(dataset: Dataset, model, *, paper_threshold: bool = False,
                 cache: Path | None = None, progress=None, config: GameConfig = DEFAULT_CONFIG,
                 cadence: Cadence = PAPER_CADENCE) -> OpenLoopData:
    """Recorded-frame outputs (cached per data and model hash) and the open-loop bundle.

    Args:
        progress: ``(rows done, rows)`` while the outcome model runs (not at all when cached).
        config: the game's constants (the scenario).
        cadence: the decision interval and horizon of the run (Methods 4.2).
    """
    from harness.norms.advantage import opening_advantage
    from harness.norms.metrics import RecordedOutcomes

    rec = RecordedOutcomes(dataset, model, cache_dir=cache, progress=progress)
    threshold = model.paper_entropy_threshold if paper_threshold else model.entropy_threshold
    return OpenLoopData.prepare(dataset, rec.probs, v_mean=model.v_mean,
                                entropy_threshold=threshold,
                                opening_advantage=opening_advantage, config=config,
                                cadence=cadence)


def select_keyframes(dataset: Dataset, count: int | None, seed: int,
                     path: Path | None = None) -> list[dict[str, Any]]:
    """The first ``count`` keyframes of the seeded 1:1:1 order (or of a keyframe file), as
    dicts."""
    from harness.data.keyframes import read_keyframes, sample_keyframes

    if path is not None:
        kfs = read_keyframes(path, dataset)
        if count is not None:
            kfs = kfs[:count]
    else:
        kfs = sample_keyframes(dataset, count, seed)
    return [{"game_id": k.game_id, "frame": int(k.frame), "role": k.role, "kind": k.kind,
             "keyframe_id": k.id} for k in kfs]


def context_at(open_loop_data: OpenLoopData, game_id: str, frame: int, role: str):
    """The PromptContext an agent taking over ``role`` of ``game_id`` at ``frame`` would see."""
    from harness.openloop.rollout import keyframe_context

    g = open_loop_data.dataset.index_of(game_id)
    last = int(open_loop_data.terminal[g])
    if not 0 <= frame < last:
        raise ValueError(f"frame {frame} outside game {game_id!r}: frames 0..{last - 1} can be "
                         f"taken over (its terminal frame is {last})")
    keyframes = keyframe_batch([{"game_id": game_id, "frame": frame, "role": role, "kind": "con"}],
                        open_loop_data.dataset.index_of)
    return keyframe_context(open_loop_data, keyframes)
