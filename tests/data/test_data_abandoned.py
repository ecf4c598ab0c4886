"""Games flagged ``abandoned`` in games.csv (a player left mid-game, docs/data-format.md):
excluded by default from keyframes, distillation and outcome-model training, counted in the
data summary (issue 25, item 3)."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import load_dataset, random_policy_dataset, write_dataset
from harness.data.games_csv import abandoned_mask
from harness.data.keyframes import extract_candidates
from harness.data.summary import game_table, population_summary


def _flagged(tmp_path, flags):
    """A written-and-read data set whose games carry the given ``abandoned`` values."""
    ds = random_policy_dataset(len(flags), seed=4)
    ds.meta["abandoned"] = np.array(flags, dtype=object)
    write_dataset(ds, tmp_path / "d")
    return load_dataset(tmp_path / "d")


def test_the_flag_is_read_from_games_csv(tmp_path):
    ds = _flagged(tmp_path, ["1", "0", "", "true", "false", "0"])
    assert abandoned_mask(ds.meta, len(ds)).tolist() == [True, False, False, True, False, False]
    assert not abandoned_mask({}, 3).any()  # no column: every game is complete
    with pytest.raises(ValueError, match="row 2, column abandoned: 'maybe'"):
        abandoned_mask({"abandoned": np.array(["0", "maybe"], dtype=object)}, 2)


def test_keyframes_exclude_abandoned_games_and_keep_the_others_unchanged(tmp_path):
    ds = _flagged(tmp_path, ["1", "0", "0", "1", "0", "0"])
    every = extract_candidates(ds, 0, include_abandoned=True)
    default = extract_candidates(ds, 0)
    gone = {str(ds.game_id[0]), str(ds.game_id[3])}
    assert gone <= set(every.game_id.tolist())
    assert not gone & set(default.game_id.tolist())
    # the other games' candidates are exactly those extracted with the flagged games included
    keep = ~np.isin(every.game_id, list(gone))
    for col in ("game_index", "frame", "role", "kind"):
        np.testing.assert_array_equal(getattr(default, col), getattr(every, col)[keep])


def test_summary_counts_abandoned_games_and_analyses_the_rest(tmp_path):
    ds = _flagged(tmp_path, ["1", "0", "0", "1", "0", "0", "0", "0", "0"])
    pop = population_summary(ds)
    assert pop.n_games == 9 and pop.n_abandoned == 2
    complete = ds.subset(np.array([i for i in range(9) if i not in (0, 3)]))
    ref = population_summary(complete)
    assert pop.outcome_shares == ref.outcome_shares
    assert pop.duration_mean_s == pytest.approx(ref.duration_mean_s)
    rows = game_table(ds).rows()
    assert [r["abandoned"] for r in rows][:4] == [True, False, False, True]


def test_distillation_and_training_leave_abandoned_games_out(tmp_path):
    from harness.distill.from_data import dataset_from_data
    from harness.norms.training import train_outcome_model

    ds = _flagged(tmp_path, ["1", "0", "0", "1", "0", "0"])
    flagged = {str(ds.game_id[0]), str(ds.game_id[3])}
    dd = dataset_from_data(ds)
    assert len(dd.game_id) and not set(dd.game_id.tolist()) & flagged
    assert dd.meta["n_abandoned_excluded"] == 2
    with_all = dataset_from_data(ds, include_abandoned=True)
    assert flagged <= set(with_all.game_id.tolist())
    # the outcome model's training and held-out games are drawn from the complete games only
    _, res = train_outcome_model(ds, epochs=1, thin=20, val_frac=0.34)
    used = set(res.train_games.tolist()) | set(res.heldout_games.tolist())
    assert used and not used & {0, 3}
    _, res_all = train_outcome_model(ds, epochs=1, thin=20, val_frac=0.34,
                                     include_abandoned=True)
    assert {0, 3} <= set(res_all.train_games.tolist()) | set(res_all.heldout_games.tolist())
