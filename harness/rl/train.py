"""PPO training of RL-Base and RL-HSN (Supp. Note 7.1) with Stable-Baselines3.

One learner in :class:`harness.closedloop.env.PedVehEnv`: each episode draws an opponent from
the pool of frozen policies, the learner's role (pedestrian or vehicle, 1/2 each) and uniform
initial conditions (Supp. Note 1.3). The reward is :class:`harness.rl.rewards.NormReward`
(eqs. S7-S17, Table S9). PPO's arguments are Table S8's (:data:`TABLE_S8`), the network the
student's LSTM actor-critic of :mod:`harness.rl.policy`, initialised from a student.

Seeding: once, at entry (python, numpy, torch, the environment's first reset; SB3's
``set_random_seed``). Checkpoints (every ``checkpoint_every`` updates, at the start of a
rollout) hold SB3's model (weights, optimizer), the random generators' states and the
environment's episode in progress (:meth:`PedVehEnv.snapshot`), so a resumed run continues
exactly as the uninterrupted one would (a test checks the final weights are identical).

The output directory (docs/rl.md): ``config.json``, ``training.csv`` and ``training.png``
(Fig. S12), ``checkpoints/``, and once finished the agent (``weights.npz``, ``scaler.json``,
``metadata.json``, read by ``rl:<dir>``) and SB3's final ``model.zip``.
"""

from __future__ import annotations

import json
import pickle
import random
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.locks import holds_lock
from harness.policies.registry import PolicyContext, UnknownPolicy, resolve, resolve_all
from harness.policies.rl import STUDENTS_DIR, read_student, student_dir, weights_hash
from harness.policies.student_net import N_SCALED, MinMaxScaler
from harness.rl.metrics import UpdateMetrics, append_row, plot_training, read_rows, truncate_rows
from harness.rl.rewards import NormReward, coefficients
from harness.version import __version__

#: Table S8: PPO's arguments (SB3 names); one environment.
TABLE_S8: dict[str, float | int] = {
    "learning_rate": 3e-5, "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2,
    "vf_coef": 0.5, "ent_coef": 0.01, "n_steps": 256, "n_epochs": 4, "batch_size": 256,
    "max_grad_norm": 0.5,
}
#: Supp. Note 7.1: decision steps per agent.
DEFAULT_STEPS = 256_000
#: Opponents of the default pool that do not always give way (docs/rl.md "The opponent
#: pool"): the three robots (Supp. Note 1.5) and five synthetic participants at the 0, 25,
#: 50, 75 and 100 % quantiles of the default population's assertiveness.
PRESSING_OPPONENTS: tuple[str, ...] = ("robot-aggressive", "robot-neutral", "robot-yielding",
                                       "proxy:H05-1", "proxy:H04-2", "proxy:H02-1",
                                       "proxy:H15-2", "proxy:H27-2")
#: The shipped imitation students ("frozen human-distilled models", Supp. Note 7.1).
STUDENT_OPPONENTS: tuple[str, ...] = ("student:hum", "student:h1-2", "student:h1-4",
                                      "student:h1-6")
#: The pool of frozen opponents by default, one drawn uniformly per episode.
DEFAULT_OPPONENTS: tuple[str, ...] = PRESSING_OPPONENTS + STUDENT_OPPONENTS
#: Used while the students are not shipped: the default pool without them.
FALLBACK_OPPONENTS: tuple[str, ...] = PRESSING_OPPONENTS
#: The student RL agents start from (Supp. Note 7.1: "the human-distilled model").
DEFAULT_INIT = "hum"
AGENT_NAMES = {"base": "RL-Base", "hsn": "RL-HSN"}


class TrainConfig(BaseModel):
    """Everything a training run depends on (``config.json``; compared on resume)."""

    model_config = ConfigDict(extra="forbid")

    reward: Literal["base", "hsn"]
    steps: int = Field(DEFAULT_STEPS, gt=0)
    seed: int = 0
    init: str | None = Field(None, description="student directory, or None (random init)")
    init_weights_sha256: str | None = None
    opponents: list[str]
    opponents_note: str | None = None
    role: Literal["random", "ped", "veh"] = "random"
    entropy_threshold: float
    entropy_threshold_source: Literal["model", "paper"] = "model"
    outcome_model: str | None = None
    outcome_model_hash: str
    v_mean: float
    population_seed: int = 0
    ppo: dict[str, float | int] = Field(default_factory=lambda: dict(TABLE_S8))
    checkpoint_every: int = Field(50, gt=0, description="updates between checkpoints")
    threads: int = Field(1, gt=0, description="torch threads")

    def same_run(self, other: TrainConfig) -> list[str]:
        """Fields that differ (checkpoint_every and threads do not change results)."""
        a, b = self.model_dump(), other.model_dump()
        return [k for k in a if k not in ("checkpoint_every", "threads") and a[k] != b[k]]


def default_opponents(ctx: PolicyContext | None = None) -> tuple[list[str], str | None]:
    """The default pool and a note when it is the fallback (students not shipped yet)."""
    ctx = ctx or PolicyContext()
    missing = []
    for name in STUDENT_OPPONENTS:
        try:
            resolve(name, ctx)
        except (UnknownPolicy, ValueError, FileNotFoundError, OSError):
            missing.append(name)
    if not missing:
        return list(DEFAULT_OPPONENTS), None
    note = (f"the imitation students {', '.join(missing)} are not shipped in this checkout: "
            f"training against the fallback pool {', '.join(FALLBACK_OPPONENTS)} instead "
            "(docs/rl.md)")
    return list(FALLBACK_OPPONENTS), note


def expand_opponents(names: list[str] | None, ctx: PolicyContext | None = None
                     ) -> tuple[list[str], str | None]:
    """``--opponents``: registry names, comma-separated; ``default`` stands for the default
    pool (so ``default,student:DIR`` adds a student to it)."""
    if not names:
        return default_opponents(ctx)
    out, note = [], None
    for n in names:
        for part in str(n).split(","):
            part = part.strip()
            if part.lower() == "default":
                pool, note = default_opponents(ctx)
                out += pool
            elif part:
                out.append(part)
    return list(dict.fromkeys(out)), note


def resolve_init(spec: str | None) -> Path | None:
    """``--init``: a student directory or shipped name; ``none`` for random weights; default
    the shipped Hum. student.

    Raises:
        FileNotFoundError: the default is not shipped yet, or ``spec`` names nothing.
    """
    if spec is not None and spec.lower() == "none":
        return None
    if spec is None:
        if not (STUDENTS_DIR / DEFAULT_INIT).is_dir():
            raise FileNotFoundError(
                f"no shipped Hum. student ({STUDENTS_DIR / DEFAULT_INIT}) to initialise from: "
                "pass --init DIR (a student directory) or --init none (random weights)")
        return STUDENTS_DIR / DEFAULT_INIT
    return student_dir(spec).resolve()


def bounds_scaler() -> MinMaxScaler:
    """The scaler of a randomly initialised agent: the observation space's bounds."""
    from harness.closedloop.env import observation_space

    box = observation_space()
    return MinMaxScaler(box.low[0, :N_SCALED].copy(), box.high[0, :N_SCALED].copy())


# -- checkpoints ------------------------------------------------------------------------------

def _checkpoints(out: Path) -> list[Path]:
    d = out / "checkpoints"
    return sorted(p for p in d.glob("update-*") if (p / "state.pkl").is_file()) \
        if d.is_dir() else []


def _save_checkpoint(out: Path, model, env, update: int, wall_s: float, keep: int = 2) -> Path:
    import torch

    root = out / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"update-{update:06d}"
    tmp = root / f".tmp-{update:06d}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    state = {"update": update, "num_timesteps": int(model.num_timesteps), "wall_s": wall_s,
             "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(),
             "python_rng": random.getstate(), "env": env.snapshot(),
             "last_episode_starts": np.asarray(model._last_episode_starts).copy()}
    with (tmp / "state.pkl").open("wb") as f:
        pickle.dump(state, f)
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    for old in _checkpoints(out)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def _load_checkpoint(path: Path, vec, env):
    import torch
    from stable_baselines3 import PPO

    with (path / "state.pkl").open("rb") as f:
        state = pickle.load(f)
    model = PPO.load(path / "model.zip", env=vec, device="cpu", force_reset=False)
    saved_obs = model._last_obs
    obs = env.restore(state["env"])[None]
    if saved_obs is not None and not np.array_equal(np.asarray(saved_obs), obs):
        raise ValueError(f"checkpoint {path}: the replayed episode does not reproduce the "
                         "saved observation (the opponents or the outcome model changed?)")
    model._last_obs = obs
    model._last_episode_starts = state["last_episode_starts"]
    torch.set_rng_state(state["torch_rng"])
    np.random.set_state(state["numpy_rng"])
    random.setstate(state["python_rng"])
    return model, state


# -- training ---------------------------------------------------------------------------------

def _callback_class():
    from stable_baselines3.common.callbacks import BaseCallback

    class _Hooks(BaseCallback):
        """Metrics per update (Fig. S12), checkpoints, and the caller's progress hook."""

        def __init__(self, out: Path, cfg: TrainConfig, env, wall_before: float,
                     resumed_at: int | None, on_update) -> None:
            super().__init__(verbose=0)
            self.out, self.cfg, self.env = out, cfg, env
            self.wall_before, self.resumed_at, self.on_update = wall_before, resumed_at, on_update
            self.acc = UpdateMetrics()
            self.n_steps = int(cfg.ppo["n_steps"])

        def wall(self) -> float:
            return self.wall_before + time.perf_counter() - self.t0

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _on_rollout_start(self) -> None:
            done = self.model.num_timesteps // self.n_steps
            if done and done % self.cfg.checkpoint_every == 0 and done != self.resumed_at:
                _save_checkpoint(self.out, self.model, self.env, done, self.wall())

        def _on_step(self) -> bool:
            self.acc.add(self.locals["infos"][0], float(self.locals["rewards"][0]),
                         bool(self.locals["dones"][0]))
            return True

        def _on_rollout_end(self) -> None:
            update = self.model.num_timesteps // self.n_steps - 1
            row = self.acc.row(update, self.model.num_timesteps, self.wall())
            append_row(self.out / "training.csv", row)
            self.acc.reset()
            if self.on_update is not None:
                self.on_update(row)

    return _Hooks


def build_model(cfg: TrainConfig, vec, scaler: MinMaxScaler,
                student_state: dict[str, np.ndarray] | None):
    """A fresh SB3 ``PPO`` with Table S8's arguments and the network of eq. S5, initialised
    from the student (``None``: random weights), seeded with ``cfg.seed``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    from harness.rl.policy import init_from_student, policy_kwargs

    set_random_seed(cfg.seed)
    model = PPO("MlpPolicy", vec, policy_kwargs=policy_kwargs(scaler), seed=cfg.seed,
                device="cpu", verbose=0, **cfg.ppo)
    init_from_student(model.policy, student_state)
    return model


def make_env(cfg: TrainConfig, om):
    """The training environment of ``cfg`` (:class:`PedVehEnv` with the norm reward)."""
    from harness.closedloop.env import PedVehEnv
    from harness.openloop.session import make_predictor

    pool = resolve_all(cfg.opponents, PolicyContext(population_seed=cfg.population_seed))
    reward = NormReward(cfg.reward, coefficients(cfg.reward, cfg.entropy_threshold),
                        v_mean=om.v_mean)
    return PedVehEnv(pool, role=cfg.role, reward=reward, predictor=make_predictor(om),
                     v_mean=om.v_mean)


@holds_lock("out", "RL training directory")  # one writer: concurrent runs duplicate updates
def train_agent(cfg: TrainConfig, out: Path,
                on_update: Callable[[dict], None] | None = None,
                log: Callable[[str], None] = print) -> Path:
    """Train (or resume, or find finished) the agent of ``cfg`` in ``out``.

    Args:
        cfg: the run's configuration.
        out: output directory.
        on_update: called with each update's metrics row (progress bars).
        log: one-line messages.

    Returns:
        ``out``, holding the finished agent.

    Raises:
        ValueError: ``out`` holds another run, or bad arguments (one-line messages).
        DirectoryLocked: another process is writing ``out``.
    """
    import torch

    n_steps = int(cfg.ppo["n_steps"])
    if cfg.steps % n_steps:
        raise ValueError(f"--steps {cfg.steps} is not a multiple of {n_steps} (steps per "
                         "update, Table S8)")
    out = Path(out)
    cfg_path = out / "config.json"
    finished = (out / "metadata.json").is_file()
    ckpts = _checkpoints(out)
    if cfg_path.is_file() and (ckpts or finished):
        diff = TrainConfig.model_validate_json(cfg_path.read_text()).same_run(cfg)
        if diff:
            raise ValueError(f"{out} holds a {'finished' if finished else 'checkpointed'} run "
                             f"with other settings ({', '.join(diff)}); choose another --out")
    if finished:
        log(f"{out}: already trained (metadata.json exists); nothing to do")
        return out
    out.mkdir(parents=True, exist_ok=True)
    cfg_path.write_text(cfg.model_dump_json(indent=2) + "\n")
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        _train(cfg, out, ckpts, on_update, log)
    finally:
        torch.set_num_threads(threads)
    return out


def _train(cfg: TrainConfig, out: Path, ckpts: list[Path], on_update, log) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from harness.norms.outcome_model import load_outcome_model

    om = load_outcome_model(cfg.outcome_model)
    if om.hash != cfg.outcome_model_hash:
        raise ValueError(f"outcome model {om.path}: hash {om.hash[:12]} is not the "
                         f"configuration's {cfg.outcome_model_hash[:12]}")
    env = make_env(cfg, om)
    vec = DummyVecEnv([lambda: env])
    if cfg.init is not None:
        student_state, scaler, student_meta = read_student(cfg.init)
    else:
        student_state, scaler, student_meta = None, bounds_scaler(), {}
    if ckpts:
        model, state = _load_checkpoint(ckpts[-1], vec, env)
        resumed_at, wall_before = int(state["update"]), float(state["wall_s"])
        truncate_rows(out / "training.csv", resumed_at)
        log(f"resuming from {ckpts[-1].name} ({model.num_timesteps} of {cfg.steps} steps)")
    else:
        (out / "training.csv").unlink(missing_ok=True)
        model = build_model(cfg, vec, scaler, student_state)
        resumed_at, wall_before = None, 0.0
    hooks = _callback_class()(out, cfg, env, wall_before, resumed_at, on_update)
    remaining = cfg.steps - int(model.num_timesteps)
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=hooks,
                    reset_num_timesteps=resumed_at is None)
    wall = hooks.wall() if hasattr(hooks, "t0") else wall_before
    _export(out, cfg, model, scaler, om, student_meta, wall)


def _export(out: Path, cfg: TrainConfig, model, scaler: MinMaxScaler, om, student_meta: dict,
            wall_s: float) -> None:
    import gymnasium
    import stable_baselines3
    import torch

    from harness.rl.policy import deployed_state

    model.save(out / "model.zip")
    np.savez_compressed(out / "weights.npz", **deployed_state(model.policy))
    scaler.save(out / "scaler.json")
    rows = read_rows(out / "training.csv")
    last = rows[-50:]

    def tail_mean(col):
        v = [r[col] for r in last if np.isfinite(r[col])]
        return float(np.mean(v)) if v else None

    ds = om.metadata.get("dataset", {})
    synthetic = (bool(ds.get("synthetic", False)) or bool(student_meta.get("synthetic", False))
                 or any(n.startswith("proxy:") for n in cfg.opponents))
    meta = {
        "name": AGENT_NAMES[cfg.reward],
        "kind": "rl",
        "reward": cfg.reward,
        "coefficients": coefficients(cfg.reward, cfg.entropy_threshold).to_dict(),
        "entropy_threshold": cfg.entropy_threshold,
        "entropy_threshold_source": cfg.entropy_threshold_source,
        "config": cfg.model_dump(),
        "steps": int(model.num_timesteps),
        "updates": len(rows),
        "wall_s": round(wall_s, 1),
        "final_metrics_last_50_updates": {c: tail_mean(c) for c in
                                          ("collision_probability", "svo_sum", "cum_entropy",
                                           "score", "collision_share")},
        "outcome_model_dataset": ds,
        "init_student": {"path": cfg.init, "name": student_meta.get("name"),
                         "synthetic": student_meta.get("synthetic")} if cfg.init else None,
        "synthetic": synthetic,
        "note": ("trained against synthetic opponents and/or an outcome model fitted on "
                 "synthetic data: its figures are synthetic" if synthetic else None),
        "weights_sha256": weights_hash(out / "weights.npz"),
        "versions": {"harness": __version__, "stable_baselines3": stable_baselines3.__version__,
                     "gymnasium": gymnasium.__version__, "torch": torch.__version__},
    }
    plot_training([(meta["name"], rows)], out / "training.png",
                  entropy_threshold=cfg.entropy_threshold,
                  title=f"{meta['name']} training dynamics (moving average 50, Fig. S12)"
                        + (" — SYNTHETIC" if synthetic else ""))
    (out / "metadata.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


__all__ = ["AGENT_NAMES", "build_model", "make_env", "DEFAULT_INIT", "DEFAULT_OPPONENTS",
           "DEFAULT_STEPS", "PRESSING_OPPONENTS", "STUDENT_OPPONENTS",
           "FALLBACK_OPPONENTS", "TABLE_S8", "TrainConfig", "default_opponents",
           "expand_opponents", "resolve_init", "train_agent", "train_seeds"]


def _train_seed_task(cfg: TrainConfig, out: str) -> str:
    """One seed of :func:`train_seeds` (a Ray task): quiet, one torch thread per task."""
    return str(train_agent(cfg, Path(out), log=lambda _msg: None))


def train_seeds(cfg: TrainConfig, out: Path, seeds: Sequence[int], *, backend: str = "local",
                address: str | None = None, log: Callable[[str], None] = print) -> list[Path]:
    """Train one agent per seed into ``out/seed-K`` (each resumable like :func:`train_agent`).

    Args:
        cfg: the configuration; its ``seed`` is replaced by each of ``seeds``.
        out: parent directory.
        seeds: the seeds.
        backend: ``local`` (one after the other here) or ``ray`` (one Ray task per seed, on the
            cluster at ``address`` or a local instance; pip install 'harness[ray]').
        log: one-line messages.

    Returns:
        the agent directories, in ``seeds`` order.
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"backend {backend!r}: expected local or ray")
    jobs = [(cfg.model_copy(update={"seed": int(k)}), out / f"seed-{int(k)}") for k in seeds]
    if backend == "local":
        return [train_agent(c, d, log=log) for c, d in jobs]
    from harness.openloop.raybackend import ray_init

    ray = ray_init(address)
    task = ray.remote(num_cpus=1)(_train_seed_task)
    futures = [task.remote(c, str(d)) for c, d in jobs]
    done = []
    for (c, _), f in zip(jobs, futures, strict=True):
        done.append(Path(ray.get(f)))
        log(f"seed {c.seed}: {done[-1]}")
    return done
