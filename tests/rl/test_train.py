"""PPO training of RL agents at small scale (a few hundred steps): the SB3 model of Table S8
and eq. S5, the command, the agent as a policy, checkpoints and exact resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from harness.closedloop.env import PedVehEnv
from harness.commands.rl import app as rl_app
from harness.game import random_conditions
from harness.game.episode import GameBatch, pairing, play_sync
from harness.policies import resolve
from harness.policies.rl import read_student
from harness.rl import train as train_mod
from harness.rl.metrics import COLUMNS, read_rows
from harness.rl.train import TABLE_S8, TrainConfig, build_model, make_env, train_agent

OPPONENTS = "robot-neutral,proxy:H01-1"


def _cfg(student, om, **kw):
    base = dict(reward="hsn", steps=512, init=str(student), opponents=OPPONENTS.split(","),
                entropy_threshold=om.entropy_threshold, outcome_model_hash=om.hash,
                v_mean=om.v_mean, checkpoint_every=1)
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, student):
    """`harness rl train --reward hsn` for 512 steps (2 updates), a checkpoint per update."""
    out = tmp_path_factory.mktemp("rl") / "hsn"
    r = CliRunner().invoke(rl_app, ["train", "--reward", "hsn", "--out", str(out), "--steps",
                                    "512", "--init", str(student), "--opponents", OPPONENTS,
                                    "--checkpoint-every", "1"])
    assert r.exit_code == 0, r.output
    return out


def test_ppo_has_table_s8_arguments_and_the_student_network(student, outcome_model):
    from stable_baselines3.common.vec_env import DummyVecEnv
    from torch import nn

    cfg = _cfg(student, outcome_model)
    env = make_env(cfg, outcome_model)
    state, scaler, _ = read_student(student)
    model = build_model(cfg, DummyVecEnv([lambda: env]), scaler, state)
    assert (model.learning_rate, model.gamma, model.gae_lambda, model.clip_range(1.0),
            model.vf_coef, model.ent_coef, model.n_envs, model.n_steps, model.n_epochs,
            model.batch_size, model.max_grad_norm) \
        == (3e-5, 0.99, 0.95, 0.2, 0.5, 0.01, 1, 256, 4, 256, 0.5)
    assert dict(TABLE_S8)["learning_rate"] == 3e-5
    pol = model.policy
    assert pol.share_features_extractor and pol.features_extractor.lstm.dropout == 0.0
    v = [m for m in pol.mlp_extractor.value_net] + [pol.value_net]
    assert [type(m) for m in v] == [nn.Linear, nn.ReLU, nn.Linear]
    assert (v[0].in_features, v[0].out_features, v[2].out_features) == (128, 64, 1)
    # initialised from the student: the policy's softmax is the student's intent softmax
    from harness.policies.student_net import make_student_net

    net = make_student_net().eval()
    net.load_state_dict({k: torch.from_numpy(a) for k, a in state.items()})
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])
    with torch.no_grad():
        student_logits = net(torch.from_numpy(scaler.transform(obs)))[0]
        dist = pol.get_distribution(torch.from_numpy(obs))
    assert torch.allclose(dist.distribution.probs, torch.softmax(student_logits, 1), atol=1e-6)


def test_train_writes_a_playable_agent(trained, outcome_model):
    meta = json.loads((trained / "metadata.json").read_text())
    assert meta["name"] == "RL-HSN" and meta["steps"] == 512 and meta["updates"] == 2
    assert meta["entropy_threshold"] == pytest.approx(outcome_model.entropy_threshold)
    assert meta["entropy_threshold_source"] == "model"
    assert meta["coefficients"]["entropy_threshold"] == pytest.approx(
        outcome_model.entropy_threshold)
    assert meta["config"]["ppo"] == TABLE_S8 and meta["synthetic"] is True
    rows = read_rows(trained / "training.csv")
    assert [r["update"] for r in rows] == [0, 1] and [r["timesteps"] for r in rows] == [256, 512]
    assert all(0 <= r["collision_probability"] <= 1 and 0 < r["svo_sum"] < 180 for r in rows)
    assert (trained / "training.png").stat().st_size > 10_000
    # rl:<dir> plays in the episode loop
    agent = resolve(f"rl:{trained}")
    c = random_conditions(np.random.default_rng(0), 4)
    batch = GameBatch.from_initial(c["ped_x0"], c["veh_y0"], c["ped_v0"], c["veh_v0"])
    res = play_sync(batch, pairing(agent, resolve("robot-neutral"), 4))
    assert (res.outcome >= 0).all()
    # the deployed network is the SB3 actor
    from stable_baselines3 import PPO

    model = PPO.load(trained / "model.zip", device="cpu")
    env = PedVehEnv(resolve("robot-neutral"))
    for s in range(5):
        obs, _ = env.reset(seed=s)
        o = env._match.ep.observation(0)
        z = agent.logits(o.window, o.frame, np.array([env._veh]))
        with torch.no_grad():
            p = model.policy.get_distribution(torch.from_numpy(obs[None])).distribution.probs
        assert np.allclose(torch.softmax(torch.from_numpy(z), 1).numpy(), p.numpy(), atol=1e-6)


def test_resume_continues_exactly(trained, tmp_path, outcome_model):
    cfg = TrainConfig.model_validate_json((trained / "config.json").read_text())
    out = tmp_path / "again"

    def stop(row):
        if row["update"] == 1:  # the second rollout is collected, not yet trained
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_agent(cfg, out, on_update=stop, log=lambda s: None)
    assert not (out / "metadata.json").exists()
    assert [p.name for p in (out / "checkpoints").iterdir()] == ["update-000001"]
    msgs = []
    train_agent(cfg, out, log=msgs.append)
    assert msgs and "resuming from update-000001" in msgs[0]
    with np.load(trained / "weights.npz") as a, np.load(out / "weights.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert np.array_equal(a[k], b[k]), k
    ra, rb = read_rows(trained / "training.csv"), read_rows(out / "training.csv")
    strip = [c for c in COLUMNS if c != "wall_s"]
    assert [[r[c] for c in strip] for r in ra] == [[r[c] for c in strip] for r in rb]
    # finished: the same command does nothing
    msgs.clear()
    train_agent(cfg, out, log=msgs.append)
    assert "already trained" in msgs[0]
    with pytest.raises(ValueError, match="finished run with other settings \\(reward"):
        train_agent(cfg.model_copy(update={"reward": "base"}), out, log=msgs.append)


def test_other_settings_in_a_checkpointed_dir_are_refused(trained, tmp_path, student,
                                                          outcome_model):
    cfg = TrainConfig.model_validate_json((trained / "config.json").read_text())
    out = tmp_path / "run"

    def stop(row):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_agent(cfg.model_copy(update={"steps": 768}), out, on_update=stop,
                    log=lambda s: None)
    # interrupted before the first checkpoint: nothing to resume, a new run may start, but a
    # checkpointed run with other settings is refused
    (out / "checkpoints" / "update-000001").mkdir(parents=True)
    (out / "checkpoints" / "update-000001" / "state.pkl").write_bytes(b"")
    with pytest.raises(ValueError, match="checkpointed run with other settings \\(seed\\)"):
        train_agent(cfg.model_copy(update={"steps": 768, "seed": 5}), out, log=lambda s: None)
    with pytest.raises(ValueError, match="multiple of 256"):
        train_agent(cfg.model_copy(update={"steps": 300}), tmp_path / "x", log=lambda s: None)


def test_paper_threshold_is_stored(tmp_path, student):
    out = tmp_path / "base"
    r = CliRunner().invoke(rl_app, ["train", "--reward", "base", "--out", str(out), "--steps",
                                    "256", "--init", str(student), "--opponents",
                                    "robot-yielding", "--paper-threshold", "--seed", "3"])
    assert r.exit_code == 0, r.output
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["name"] == "RL-Base" and meta["entropy_threshold"] == 5.27
    assert meta["entropy_threshold_source"] == "paper"
    assert meta["coefficients"]["entropy_threshold"] is None  # E_0 is not a term of RL-Base
    assert meta["config"]["seed"] == 3 and meta["config"]["opponents"] == ["robot-yielding"]


def test_defaults_fall_back_with_a_note_until_the_students_ship(tmp_path, monkeypatch):
    names, note = train_mod.expand_opponents(None)
    if note is not None:  # the imitation students are not in this checkout
        assert names == list(train_mod.FALLBACK_OPPONENTS) and "fallback" in note
    else:
        assert names == list(train_mod.DEFAULT_OPPONENTS)
    names, _ = train_mod.expand_opponents(["default,robot-neutral", "hold"])
    assert names[-1] == "hold" and "robot-neutral" in names and len(names) == len(set(names))
    monkeypatch.setattr(train_mod, "STUDENTS_DIR", tmp_path / "none")
    with pytest.raises(FileNotFoundError, match="--init DIR"):
        train_mod.resolve_init(None)
    assert train_mod.resolve_init("none") is None
    monkeypatch.setattr(train_mod, "STUDENTS_DIR", tmp_path)
    (tmp_path / "hum").mkdir()
    assert train_mod.resolve_init(None) == tmp_path / "hum"


def test_cli_bad_input_is_one_line(tmp_path, student):
    runner = CliRunner()
    r = runner.invoke(rl_app, ["train", "--reward", "greedy", "--out", str(tmp_path / "a")])
    assert r.exit_code == 2 and "--reward 'greedy'" in r.output
    r = runner.invoke(rl_app, ["train", "--reward", "base", "--out", str(tmp_path / "a"),
                               "--init", str(student), "--opponents", "robot-nuetral"])
    assert r.exit_code == 2 and "did you mean robot-neutral" in r.output
    r = runner.invoke(rl_app, ["train", "--reward", "base", "--out", str(tmp_path / "a"),
                               "--init", str(tmp_path / "missing")])
    assert r.exit_code == 2 and "no such directory" in r.output
    r = runner.invoke(rl_app, ["info", str(tmp_path / "missing")])
    assert r.exit_code == 2 and "rl agent" in r.output
