"""harness.policies: every agent as a :class:`~harness.types.Policy`, and the one registry that
resolves them by name (docs/policies.md).

The protocol lives in :mod:`harness.types` and the episode loop in
:mod:`harness.game.episode`, below every stage that implements a policy (the robot and the
synthetic participants in :mod:`harness.population`); this stage adds ``hold``, ``human``,
``llm:*`` (and the distilled and RL policies) and the registry.
"""

from harness.policies.reference import DECISION_INTERVAL, HoldPolicy, ReplayPolicy
from harness.policies.registry import (
    REFERENCE_NAMES,
    PolicyContext,
    UnknownPolicy,
    entries,
    known_names,
    register_kind,
    register_policy,
    resolve,
    resolve_all,
    validate_name,
)

__all__ = [
    "DECISION_INTERVAL", "HoldPolicy", "PolicyContext", "REFERENCE_NAMES", "ReplayPolicy",
    "UnknownPolicy", "entries", "known_names", "register_kind", "register_policy", "resolve",
    "resolve_all", "validate_name",
]
