"""The RL environments (harness.closedloop.env): APIs, spaces, observations, the one loop."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from harness.closedloop.env import ACTION_CODES, FinalScore, PedVehEnv, observation_space
from harness.closedloop.parallel_env import PedVehParallelEnv
from harness.game import ACC, DEC, HOLD
from harness.game.episode import GameBatch, pairing, play_sync
from harness.policies import HoldPolicy, resolve
from harness.policies.rl import MODE_CODES

# pedestrian-advantaged position and speed (Table S3): ped -14 m at 1.8 m/s, veh -32 m at 2.4
ADV = (-14.0, -32.0, 1.8, 2.4)


@pytest.fixture(scope="module")
def outcome_predictor():
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop.session import make_predictor

    model = load_outcome_model()
    return make_predictor(model), model


def _pool():
    return [resolve(n) for n in ("robot-aggressive", "proxy:H01-1", "hold")]


def test_parallel_env_passes_pettingzoo_api_test_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(PedVehParallelEnv(), num_cycles=1000)


def test_gym_env_passes_gymnasium_check_env_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # no render modes are declared, so the render check has nothing to test
        check_env(PedVehEnv(_pool()), skip_render_check=True)


def test_actions_are_con_acc_dec_in_that_order():
    assert list(ACTION_CODES) == [HOLD, ACC, DEC] == list(MODE_CODES)
    env = PedVehParallelEnv()
    env.reset(options={"initial": ADV})
    env.step({"pedestrian": 1, "vehicle": 2})  # acc, dec
    s = env.state()
    assert s[1] == pytest.approx(1.8 + 1.5 * 0.05)  # Table S2: a_acc 1.5 m/s^2
    assert s[3] == pytest.approx(2.4 - 6.0 * 0.05)  # vehicle a_dec 6 m/s^2
    env.step({"pedestrian": 0, "vehicle": 0})  # con
    assert env.state()[1] == pytest.approx(1.875) and env.state()[3] == pytest.approx(2.1)


def test_observation_is_the_student_window_from_each_agents_perspective():
    env = PedVehParallelEnv()
    obs, _ = env.reset(options={"initial": ADV})
    ped = obs["pedestrian"]
    assert ped.shape == (20, 10) and ped.dtype == np.float32
    # frame 0, every row (left padding): ego pos, v, dist, ttc, opp pos, v, dist, ttc, t, role
    want = [-14.0, 1.8, 14.0, 14.0 / 1.8, -32.0, 2.4, 32.0, 10.0, 0.0, 0.0]  # ttc capped at 10
    assert np.allclose(ped, np.array(want, np.float32)[None].repeat(20, 0), atol=1e-5)
    veh = obs["vehicle"]
    want_v = [-32.0, 2.4, 32.0, 10.0, -14.0, 1.8, 14.0, 14.0 / 1.8, 0.0, 1.0]
    assert np.allclose(veh[-1], want_v, atol=1e-5)
    obs, *_ = env.step({"pedestrian": 1, "vehicle": 0})
    ped = obs["pedestrian"]
    v1 = 1.8 + 0.075
    x1 = -14.0 + v1 * 0.05
    assert np.allclose(ped[-1, :4], [x1, v1, -x1, -x1 / v1], atol=1e-5)
    assert ped[-1, 8] == pytest.approx(0.05)
    assert np.allclose(ped[:-1], ped[0])  # the rest is still the padded first frame
    assert np.allclose(obs["vehicle"][-1, 4:8], ped[-1, :4])
    box = observation_space()
    assert box.contains(ped) and box.contains(obs["vehicle"])


def test_default_reward_is_the_final_score():
    # hold against hold from ADV: the pedestrian crosses first at frame 184 (see
    # tests/game/test_episode.py): 100 and 50 points (eq. S1), no reward before the end
    env = PedVehParallelEnv()
    env.reset(options={"initial": ADV})
    totals = {"pedestrian": 0.0, "vehicle": 0.0}
    steps = 0
    while env.agents:
        _, rew, term, trunc, info = env.step({"pedestrian": 0, "vehicle": 0})
        steps += 1
        if not any(term.values()):
            assert rew == {"pedestrian": 0.0, "vehicle": 0.0}
        for a in totals:
            totals[a] += rew[a]
    assert steps == 184 and term == {"pedestrian": True, "vehicle": True}
    assert not any(trunc.values())
    assert totals == {"pedestrian": 100.0, "vehicle": 50.0}
    assert info["pedestrian"]["outcome"] == "ped_first"
    assert info["vehicle"]["score"] == 50.0 and info["vehicle"]["opponent_score"] == 100.0


def test_max_cycles_truncates():
    env = PedVehParallelEnv(max_cycles=5)
    env.reset(seed=1)
    for _ in range(5):
        _, _, term, trunc, _ = env.step({"pedestrian": 0, "vehicle": 0})
    assert trunc == {"pedestrian": True, "vehicle": True} and not any(term.values())
    assert env.agents == []
    with pytest.raises(RuntimeError, match="no live agents"):
        env.step({"pedestrian": 0, "vehicle": 0})


def test_gym_env_is_the_episode_loop_learner_replaying_a_policy_matches_play():
    # the yielding robot as pedestrian against hold, played by play_sync; then the same
    # actions fed to the learner of PedVehEnv: same game, same end, same scores
    robot = resolve("robot-yielding")
    batch = GameBatch.from_initial(*[[v] for v in ADV])
    ref = play_sync(batch, pairing(robot, HoldPolicy(), 1), record=True)
    env = PedVehEnv(HoldPolicy())
    env.reset(seed=0, options={"initial": ADV, "role": "ped"})
    index = {HOLD: 0, ACC: 1, DEC: 2}
    total, steps = 0.0, 0
    while True:
        a = index[int(ref.ped_actions[0, steps])]
        _, r, term, trunc, info = env.step(a)
        total += r
        steps += 1
        if term or trunc:
            break
    assert steps == ref.terminal_frame[0]
    assert total == pytest.approx(ref.ped_score[0]) and info["score"] == ref.ped_score[0]
    assert info["opponent_score"] == ref.veh_score[0]


def test_gym_env_draws_opponent_role_and_uniform_conditions_from_its_seed():
    env = PedVehEnv(_pool())
    seen, roles, draws = set(), set(), []
    for ep in range(60):
        _, info = env.reset(seed=ep)
        seen.add(info["opponent"])
        roles.add(info["role"])
        draws.append(info["initial"])
    assert seen == {p.name for p in _pool()} and roles == {"ped", "veh"}
    d = np.array(draws)
    p_off, v_off = d[:, 0] + 15.0, d[:, 2] - 1.5  # Supp. Note 1.3: offsets of the pedestrian
    assert (np.abs(p_off) <= 1.5).all() and (np.abs(v_off) <= 0.45).all()
    assert np.allclose(d[:, 1], -30.0 - 2.0 * p_off) and np.allclose(d[:, 3], 3.0 - 2.0 * v_off)
    _, a = env.reset(seed=7)
    _, b = env.reset(seed=7)
    assert a == b


def test_snapshot_restore_rebuilds_the_episode_in_progress():
    env = PedVehEnv(_pool(), max_steps=400)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        last, *_ = env.step(int(rng.integers(3)))
    snap = env.snapshot()
    cont = [env.step(int(a)) for a in (1, 1, 0, 2, 0)]
    other = PedVehEnv(_pool(), max_steps=400)
    assert np.array_equal(other.restore(snap), last)
    again = [other.step(int(a)) for a in (1, 1, 0, 2, 0)]
    for x, y in zip(cont, again, strict=True):
        assert np.array_equal(x[0], y[0]) and x[1:4] == y[1:4] and x[4] == y[4]
    # the generator continues identically too: the next episodes match
    assert env.reset()[1] == other.reset()[1]


def test_outcome_model_feeds_probabilities_and_entropy(outcome_predictor):
    from harness.norms.features import state_features

    predictor, model = outcome_predictor
    env = PedVehEnv(HoldPolicy(), predictor=predictor, v_mean=model.v_mean)
    _, info0 = env.reset(seed=0, options={"initial": ADV, "role": "veh"})
    _, _, _, _, info = env.step(1)
    win = env._match.ep.observation(0).window
    p = model.predict_windows(state_features(win))[0]
    assert info["p_col"] == pytest.approx(float(p[2]), abs=1e-6)
    h = -sum(float(q) * math.log2(float(q)) for q in p if q > 0)
    assert info["cum_entropy"] == pytest.approx(info0["cum_entropy"] + 0.05 * h, abs=1e-6)


def test_bad_input_gets_one_line_errors():
    env = PedVehEnv(_pool())
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside"):
        env.step(3)
    with pytest.raises(ValueError, match="not in the pool"):
        env.reset(options={"opponent": "robot-neutral"})
    with pytest.raises(ValueError, match="options\\['initial'\\]"):
        env.reset(options={"initial": (5.0, -30.0, 1.5, 3.0)})
    with pytest.raises(ValueError, match="needs the outcome model"):
        PedVehEnv(_pool(), reward=_NeedsOutcomes())
    with pytest.raises(ValueError, match="no action for vehicle"):
        pz = PedVehParallelEnv()
        pz.reset(seed=0)
        pz.step({"pedestrian": 0})


class _NeedsOutcomes(FinalScore):
    name = "needs"
    needs_outcomes = True


class _AsyncHold:
    """A target policy whose player answers with a coroutine, as LLM policies do."""

    name, output, interval, needs_outcomes = "async-hold", "target", 10, False

    def start(self, seats):
        class _P:
            async def act(self, obs):
                from harness.types import Choice

                return Choice(obs.current_speed.copy())
        return _P()


def test_asynchronous_opponents_are_stepped_on_an_event_loop():
    env = PedVehEnv([_AsyncHold()])
    env.reset(seed=0, options={"initial": ADV, "role": "ped"})
    steps = 0
    while True:
        _, r, term, trunc, info = env.step(0)
        steps += 1
        if term or trunc:
            break
    assert steps == 184 and info["score"] == 100.0  # as hold against hold
    env.close()
