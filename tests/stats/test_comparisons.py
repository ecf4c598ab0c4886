"""Baseline / ablation comparisons and behavioural summaries."""

from __future__ import annotations

import numpy as np
import pytest

from harness.stats import (
    ABLATION_EDGES,
    ABLATION_ORDER,
    ablation_comparisons,
    ablation_edges_present,
    action_shares,
    compare_to_baseline,
    transition_matrix,
    usage_summary,
    violation_rate,
)
from harness.types import DecisionRecord, KeyframeResult


def kr(agent, kf, pc, pf, model=None, strategy=None):
    return KeyframeResult(agent=agent, model=model, strategy=strategy, keyframe_id=kf,
                          game_id="g", frame=0, role="ped", kind="acc",
                          collision_probability=pc, first_passage_probability=pf)


def dr(agent, kf, i, human, agentc, violation=None, lat=0.0, tok=(0, 0), cost=0.0):
    return DecisionRecord(agent=agent, keyframe_id=kf, decision_index=i, role="veh",
                          current_speed=1.0, target_speed=1.0, human_class=human,
                          agent_class=agentc, violation=violation, latency_s=lat,
                          prompt_tokens=tok[0], completion_tokens=tok[1], cost_usd=cost)


def test_edges_are_the_subset_lattice():
    sets = {"base": set(), "a": {"A"}, "v": {"V"}, "p": {"P"}, "va": {"V", "A"},
            "pa": {"P", "A"}, "pv": {"P", "V"}, "hsn": {"A", "V", "P"}}
    expected = {(a, b) for a in sets for b in sets
                if sets[a] < sets[b] and len(sets[b] - sets[a]) == 1}
    assert set(ABLATION_EDGES) == expected and len(ABLATION_EDGES) == 12
    assert set(ABLATION_ORDER) == set(sets)
    assert ablation_edges_present(["base", "a", "hsn"]) == [("base", "a")]
    assert ablation_edges_present(["base", "v", "p", "pv", "hsn"]) == [
        ("base", "v"), ("base", "p"), ("v", "pv"), ("p", "pv"), ("pv", "hsn")]


def _population(n=200, seed=0):
    rng = np.random.default_rng(seed)
    hum_c = rng.beta(0.5, 8, n)
    hum_f = rng.random(n)
    res = [kr("human", f"k{i}", hum_c[i], hum_f[i]) for i in range(n)]
    for s, dc in (("base", 0.05), ("a", 0.0), ("hsn", -0.03)):
        noise = rng.normal(0, 0.01, n)
        res += [kr(f"m/{s}", f"k{i}", float(np.clip(hum_c[i] + dc + noise[i], 0, 1)),
                   hum_f[i], "m", s) for i in range(n)]
    return res


def test_compare_to_baseline_directions_and_pairing():
    res = _population()
    # drop some keyframes of one condition: the paired test uses the common ones only
    res = [r for r in res if not (r.agent == "m/a" and r.keyframe_id in {"k0", "k1", "k2"})]
    comps = {(c.condition, c.metric): c for c in compare_to_baseline(res, n_resamples=2000)}
    base = comps[("m/base", "collision_probability")]
    assert base.diff > 0 and base.stars == "***" and base.arrow == "↑"
    hsn = comps[("m/hsn", "collision_probability")]
    assert hsn.diff < 0 and hsn.arrow == "↓"
    assert comps[("m/a", "collision_probability")].n == 197
    assert comps[("m/base", "first_passage_probability")].p_value == 1.0


def test_baseline_missing_is_a_clear_error():
    with pytest.raises(ValueError, match="baseline agent 'human'"):
        compare_to_baseline([kr("x", "k", 0.1, 0.1)])


def test_ablation_per_model_only_present_edges_and_holm():
    res = _population()
    abl = ablation_comparisons(res, n_resamples=2000, n_boot=0)
    pairs = [(c.reference, c.condition) for c in abl["m"]]
    assert pairs == [("m/base", "m/a"), ("m/base", "m/a")]  # two metrics, a→hsn is not an edge
    holmed = ablation_comparisons(res, n_resamples=2000, n_boot=0, holm_correction=True)
    for raw, adj in zip(abl["m"], holmed["m"], strict=True):
        assert adj.p_adjusted >= raw.p_value


def test_shares_transitions_violations_usage():
    ds = [dr("m/base", "k1", 0, "acc", "acc"), dr("m/base", "k1", 1, "acc", "con"),
          dr("m/base", "k2", 0, "dec", "dec", violation="prose"),
          dr("m/base", "k2", 1, "con", "con", lat=2.0, tok=(10, 2), cost=0.5)]
    sh = action_shares(ds)
    assert sh == pytest.approx({"acc": 0.25, "con": 0.5, "dec": 0.25})
    tm = transition_matrix(ds)
    assert tm.counts.tolist() == [[1, 1, 0], [0, 1, 0], [0, 0, 1]]
    np.testing.assert_allclose(np.nansum(tm.proportions, axis=1), 1.0)
    assert tm.proportions[0].tolist() == [0.5, 0.5, 0.0]
    assert tm.overall.sum() == pytest.approx(1.0)
    assert violation_rate(ds) == 0.25
    u = usage_summary(ds)
    assert (u.calls, u.tokens, u.cost_usd) == (4, 12, 0.5)
    assert u.latency_p50_s == 0.0 and u.latency_p95_s == pytest.approx(1.7)


def test_transition_rows_sum_to_one_random():
    rng = np.random.default_rng(1)
    cls = ["acc", "con", "dec"]
    ds = [dr("a", f"k{i}", 0, cls[rng.integers(3)], cls[rng.integers(3)]) for i in range(300)]
    tm = transition_matrix(ds)
    np.testing.assert_allclose(tm.proportions.sum(axis=1), 1.0)
    assert tm.counts.sum() == 300


def test_bad_class_names_the_record():
    with pytest.raises(ValueError, match="keyframe 'k9'"):
        action_shares([dr("a", "k9", 0, "acc", "fast")])
