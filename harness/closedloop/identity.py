"""Per-pairing identities of closed-loop experiments (issue 30; docs/closedloop.md "Resume").

A pairing's games are determined by its two policies, the initial conditions (kind, seed,
games), the policy seed, the game's constants and the code. A resumed tournament keeps a
pairing's games only while its identity is unchanged, and plays a changed pairing again; a
``match --out`` directory holding other games is refused naming what changed. Policy
identities use what the open loop's condition identities use
(:func:`harness.openloop.identity.condition_entries`):

* an ``llm:`` policy: its model's :meth:`~harness.providers.registry.ModelSpec.identity`
  (litellm model, endpoint, request parameters, header fingerprints, a non-default backend),
  the strategy, the template's version and hash, the strict protocol, the entropy threshold
  and v_mean rendered into its prompts;
* a trained policy (``student:``, ``rl:``): its ``identity`` attribute (the weights' hash);
* any policy: its name.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.identity import identity_hash
from harness.paths import code_fingerprint


def policy_identity(policy: Any) -> dict[str, Any]:
    """What determines a resolved policy's play besides the game (JSON-ready, no secret)."""
    out: dict[str, Any] = {"policy": policy.name}
    client, templates = getattr(policy, "client", None), getattr(policy, "templates", None)
    if client is not None and templates is not None and hasattr(policy, "strategy"):
        s = policy.strategy
        info = templates.info(s)
        out.update(model=client.registry.get(policy.model).identity(), strategy=s,
                   template_version=info.version, template_hash=templates.template_hash(s),
                   strict_protocol=bool(getattr(policy, "strict_protocol", False)),
                   entropy_threshold=getattr(policy, "entropy_threshold", None),
                   v_mean=getattr(policy, "v_mean", None))
    ident = getattr(policy, "identity", None)
    if isinstance(ident, str):
        out["weights"] = ident
    return out


def pairing_identity(ped: Mapping[str, Any], veh: Mapping[str, Any], *, games: int,
                     seed: int, policy_seed: int, conditions: str,
                     config: GameConfig = DEFAULT_CONFIG) -> str:
    """The hash of everything that determines one pairing's games."""
    return identity_hash({"ped": dict(ped), "veh": dict(veh), "games": games, "seed": seed,
                          "policy_seed": policy_seed, "conditions": conditions,
                          "game": config.model_dump(mode="json"),
                          "code_version": code_fingerprint()})


def changed_policies(before: Mapping[str, Any] | None, now: Mapping[str, Any]) -> list[str]:
    """The names of policies whose identity differs between two ``name -> identity`` maps
    (every policy of ``now`` when ``before`` is unknown)."""
    before = before or {}
    return [n for n, ident in now.items() if before.get(n) != ident]


def describe_change(before: Mapping[str, Any] | None, now: Mapping[str, Any]) -> str:
    """One phrase naming what changed in a policy's identity (``template_hash``,
    ``weights``, ``model``, ...)."""
    if not before:
        return "not recorded"
    keys = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    return ", ".join(keys) or "unchanged"


__all__ = ["changed_policies", "describe_change", "pairing_identity", "policy_identity"]
