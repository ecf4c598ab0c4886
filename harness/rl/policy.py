"""The actor-critic of Supp. Note 7.1 in Stable-Baselines3 terms (eq. S5).

SB3's ``ActorCriticPolicy`` expresses the network exactly, with

* the features extractor :class:`StudentLSTMExtractor`: the student's min-max scaling of the
  nine physical features (Supp. Note 5.1, fixed buffers) and its two-layer LSTM (hidden 128)
  over the 20-frame window, whose last hidden state is h_t (eq. S5), shared by actor and
  critic (``share_features_extractor=True``);
* ``net_arch=dict(pi=[64], vf=[64])`` with ``activation_fn=nn.ReLU``: the actor
  ``Linear(128, 64) -> ReLU -> Linear(64, 3)`` (SB3's ``mlp_extractor.policy_net`` and
  ``action_net``), whose logits SB3's ``CategoricalDistribution`` turns into the softmax over
  {con, acc, dec} (eqs. S4, S5); the critic ``Linear(128, 64) -> ReLU -> Linear(64, 1)``
  (``mlp_extractor.value_net`` and ``value_net``), the value head 128 -> 64 -> 1;
* ``ortho_init=False`` so that SB3 does not overwrite the student's weights:
  :func:`init_from_student` copies the student's LSTM and its intent head (the same
  FC 64-ReLU-3 shape over the same three modes, Supp. Note 5.2) into the extractor and the
  actor, and gives the critic SB3's own orthogonal initialisation (gains sqrt(2) and 1).

The only departure: the LSTM's inter-layer dropout (0.2 in the student) is 0 here, because
SB3's ``PPO.train`` puts the policy in training mode, which would make the probability ratio
q_t(θ) of eq. S6 noisy even before any update (docs/decisions.md). Dropout has no weights, so
the student's weights transfer unchanged and deployment (eval mode) is unaffected.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from harness.policies.student_net import HEAD, HIDDEN, N_SCALED, N_STUDENT_FEATURES, MinMaxScaler


class StudentLSTMExtractor(BaseFeaturesExtractor):
    """Scaled window -> the student's 2-layer LSTM -> h_t (B, 128) (eqs. S3, S5).

    Args:
        observation_space: the (20, 10) box of :func:`harness.closedloop.env.observation_space`.
        scaler_min, scaler_max: the student's min-max scaler (9 values each, Supp. Note 5.1).
        hidden: LSTM hidden size (128).
    """

    def __init__(self, observation_space: spaces.Box, scaler_min: list[float],
                 scaler_max: list[float], hidden: int = HIDDEN) -> None:
        super().__init__(observation_space, features_dim=hidden)
        lo = torch.tensor(np.asarray(scaler_min, np.float32))
        span = np.asarray(scaler_max, np.float32) - np.asarray(scaler_min, np.float32)
        span = torch.tensor(np.where(span > 0, span, 1.0).astype(np.float32))
        if lo.shape != (N_SCALED,) or span.shape != (N_SCALED,):
            raise ValueError(f"scaler_min / scaler_max must have {N_SCALED} values")
        self.register_buffer("scale_min", lo)
        self.register_buffer("scale_span", span)
        self.lstm = nn.LSTM(N_STUDENT_FEATURES, hidden, num_layers=2, dropout=0.0,
                            batch_first=True)

    def scale(self, obs: torch.Tensor) -> torch.Tensor:
        """:meth:`MinMaxScaler.transform` in torch (the role column is left as it is)."""
        phys = (obs[..., :N_SCALED] - self.scale_min) / self.scale_span
        return torch.cat([phys, obs[..., N_SCALED:]], dim=-1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out, _ = self.lstm(self.scale(obs))
        return out[:, -1, :]


def policy_kwargs(scaler: MinMaxScaler) -> dict:
    """``policy_kwargs`` of :class:`stable_baselines3.PPO` for the network of eq. S5."""
    return {
        "features_extractor_class": StudentLSTMExtractor,
        "features_extractor_kwargs": {"scaler_min": [float(v) for v in scaler.minimum],
                                      "scaler_max": [float(v) for v in scaler.maximum]},
        "share_features_extractor": True,
        "net_arch": {"pi": [HEAD], "vf": [HEAD]},
        "activation_fn": nn.ReLU,
        "ortho_init": False,
    }


def _copy(dst: torch.Tensor, src: np.ndarray, name: str) -> None:
    if tuple(dst.shape) != tuple(src.shape):
        raise ValueError(f"student weight {name}: shape {src.shape}, network {tuple(dst.shape)}")
    with torch.no_grad():
        dst.copy_(torch.from_numpy(np.asarray(src, np.float32)))


def init_from_student(policy: ActorCriticPolicy, state: dict[str, np.ndarray] | None) -> None:
    """Initialise the actor-critic: LSTM and actor from a student's state dict (``None``:
    SB3's orthogonal initialisation of the actor, PyTorch's of the LSTM); the critic always
    gets SB3's orthogonal initialisation."""
    init = policy.init_weights
    policy.mlp_extractor.value_net.apply(partial(init, gain=np.sqrt(2)))
    policy.value_net.apply(partial(init, gain=1.0))
    if state is None:
        policy.mlp_extractor.policy_net.apply(partial(init, gain=np.sqrt(2)))
        policy.action_net.apply(partial(init, gain=0.01))
        return
    lstm = policy.features_extractor.lstm
    for name, p in lstm.named_parameters():
        _copy(p, state[f"lstm.{name}"], f"lstm.{name}")
    fc = policy.mlp_extractor.policy_net[0]
    _copy(fc.weight, state["intent.0.weight"], "intent.0.weight")
    _copy(fc.bias, state["intent.0.bias"], "intent.0.bias")
    _copy(policy.action_net.weight, state["intent.2.weight"], "intent.2.weight")
    _copy(policy.action_net.bias, state["intent.2.bias"], "intent.2.bias")


def deployed_state(policy: ActorCriticPolicy) -> dict[str, np.ndarray]:
    """The float32 state dict of :func:`harness.policies.rl.make_rl_net` (LSTM and actor)."""
    out = {f"lstm.{k}": v.detach().cpu().numpy().astype(np.float32)
           for k, v in policy.features_extractor.lstm.state_dict().items()}
    fc, head = policy.mlp_extractor.policy_net[0], policy.action_net
    out["policy.0.weight"] = fc.weight.detach().cpu().numpy().astype(np.float32)
    out["policy.0.bias"] = fc.bias.detach().cpu().numpy().astype(np.float32)
    out["policy.2.weight"] = head.weight.detach().cpu().numpy().astype(np.float32)
    out["policy.2.bias"] = head.bias.detach().cpu().numpy().astype(np.float32)
    return out


__all__ = ["StudentLSTMExtractor", "deployed_state", "init_from_student", "policy_kwargs"]
