"""The environments for RL users outside the project: ``gymnasium.make`` by name (docs/rl.md
"Gymnasium registration").

``import harness`` registers ``harness/PedVeh-v0`` with Gymnasium (when Gymnasium is
installed); its entry point is :func:`make_env`, which builds a
:class:`harness.closedloop.env.PedVehEnv` whose opponents are *names* of the policy registry
(``harness.policies.resolve``), so no ``Policy`` object has to be built by hand::

    import gymnasium, harness
    env = gymnasium.make("harness/PedVeh-v0", opponents="robot-neutral,proxy:H01-1")

The reward is the agent's own final score (eq. S1) by default, or ``reward="base"`` /
``"hsn"`` for RL-Base / RL-HSN's rewards (eqs. S12, S16, Table S9) with the shipped outcome
model (or ``outcome_model=DIR``).
"""

from __future__ import annotations

from collections.abc import Sequence

ENV_ID = "harness/PedVeh-v0"
REWARDS = ("final", "base", "hsn")


def _names(opponents: str | Sequence[str]) -> list[str]:
    parts = [opponents] if isinstance(opponents, str) else list(opponents)
    names = [p.strip() for s in parts for p in str(s).split(",") if p.strip()]
    if not names:
        raise ValueError(f"{ENV_ID}: no opponent given (opponents='robot-neutral,...')")
    return names


def make_env(opponents: str | Sequence[str] = "robot-neutral", *, role: str = "random",
             reward: str = "final", outcome_model: str | None = None,
             paper_threshold: bool = False, max_steps: int | None = None,
             render_mode: str | None = None):
    """A :class:`~harness.closedloop.env.PedVehEnv` against opponents named in the registry.

    Args:
        opponents: registry names, comma-separated or a list (``robot-neutral``,
            ``proxy:H01-1``, ``student:hum``, ``rl:hsn``, ``hold``, ...); one is drawn per
            episode.
        role: the learner's role, ``random`` (per episode), ``ped`` or ``veh``.
        reward: ``final`` (own final score), ``base`` (eq. S12) or ``hsn`` (eq. S16).
        outcome_model: outcome-model directory for rewards or opponents that need it
            (default: the shipped model).
        paper_threshold: HSN's E_0 = 5.27 (the paper's) instead of the model's threshold.
        max_steps: truncate episodes after this many steps.
        render_mode: only ``None`` (the environment does not render).

    Raises:
        ValueError: an unknown reward, role or render mode; an unknown policy name
            (the registry's one-line message, with close matches).
    """
    from harness.closedloop.env import PedVehEnv
    from harness.policies import resolve

    if reward not in REWARDS:
        raise ValueError(f"{ENV_ID}: unknown reward {reward!r}; expected one of "
                         f"{', '.join(REWARDS)}")
    if render_mode is not None:
        raise ValueError(f"{ENV_ID}: render_mode {render_mode!r} is not supported (none is)")
    try:
        pool = [resolve(n) for n in _names(opponents)]
    except KeyError as exc:  # the registry's UnknownPolicy
        raise ValueError(f"{ENV_ID}: {exc}") from None
    needs_model = reward != "final" or any(p.needs_outcomes for p in pool)
    predictor, rew, v_mean = None, None, None
    if needs_model:
        from harness.norms.outcome_model import load_outcome_model
        from harness.openloop.session import make_predictor
        from harness.rl.rewards import NormReward, coefficients

        om = load_outcome_model(outcome_model)
        predictor, v_mean = make_predictor(om), om.v_mean
        if reward != "final":
            e0 = om.paper_entropy_threshold if paper_threshold else om.entropy_threshold
            rew = NormReward(reward, coefficients(reward, e0), v_mean=om.v_mean)
    return PedVehEnv(pool, role=role, reward=rew, predictor=predictor, v_mean=v_mean,
                     max_steps=max_steps)


def register_gymnasium() -> bool:
    """Register :data:`ENV_ID` with Gymnasium (idempotent); False if Gymnasium is missing."""
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # pragma: no cover - gymnasium is a declared dependency
        return False
    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point="harness.rl.envs:make_env", disable_env_checker=False)
    return True


__all__ = ["ENV_ID", "REWARDS", "make_env", "register_gymnasium"]
