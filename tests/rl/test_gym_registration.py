"""``gymnasium.make("harness/PedVeh-v0", opponents=...)`` with registry names, and any SB3
algorithm trained on it in a few lines (docs/rl.md "Gymnasium registration")."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import harness  # noqa: F401  (registers the environment)
from harness.rl.envs import ENV_ID


def test_make_by_name_passes_the_checker_and_draws_from_the_named_pool():
    env = gymnasium.make(ENV_ID, opponents="robot-neutral,proxy:H01-1")
    check_env(env.unwrapped, skip_render_check=True)
    seen = set()
    for s in range(12):
        _, info = env.reset(seed=s)
        seen.add(info["opponent"])
    assert seen == {"robot-neutral", "proxy:H01-1"}
    # a seeded reset fixes the episode
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    env.close()


def test_a_list_of_names_and_a_fixed_role():
    env = gymnasium.make(ENV_ID, opponents=["hold"], role="ped")
    _, info = env.reset(seed=0)
    assert info["opponent"] == "hold" and info["role"] == "ped"
    done, total = False, 0.0
    while not done:
        _, r, term, trunc, info = env.step(1)  # always accelerate
        total += r
        done = term or trunc
    assert total == info["score"]  # the default reward: the own final score (eq. S1)


def test_bad_names_and_arguments_get_one_line_messages():
    with pytest.raises(ValueError, match="unknown policy 'robot-nuetral'.*robot-neutral"):
        gymnasium.make(ENV_ID, opponents="robot-nuetral")
    with pytest.raises(ValueError, match="unknown reward 'score'"):
        gymnasium.make(ENV_ID, reward="score")
    with pytest.raises(ValueError, match="no opponent"):
        gymnasium.make(ENV_ID, opponents=" , ")


def test_the_hsn_reward_with_the_shipped_outcome_model():
    env = gymnasium.make(ENV_ID, opponents="robot-yielding", reward="hsn", max_steps=5)
    env.reset(seed=0)
    _, r, _, _, info = env.step(0)
    assert np.isfinite(r) and r != 0.0 and 0.0 <= info["p_col"] <= 1.0


@pytest.mark.parametrize("algo", ["PPO", "DQN"])
def test_any_sb3_algorithm_trains_in_a_few_lines(algo):
    import stable_baselines3 as sb3

    env = gymnasium.make(ENV_ID, opponents="robot-neutral", max_steps=40)
    kw = dict(n_steps=32, batch_size=32, n_epochs=1) if algo == "PPO" else dict(
        learning_starts=16, buffer_size=256, batch_size=16)
    model = getattr(sb3, algo)("MlpPolicy", env, seed=0, device="cpu", **kw)
    model.learn(64)
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
