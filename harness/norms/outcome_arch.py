"""The outcome network's architecture as numbers (Supp. Note 6.2, Fig. S11), torch-free.

A two-layer LSTM (input :data:`~harness.norms.features.N_FEATURES` = 8, hidden
:data:`HIDDEN` = 128) and a head Linear(128, :data:`HEAD` = 64) -> ReLU -> Dropout ->
Linear(64, :data:`N_CLASSES` = 3). :mod:`harness.norms.outcome_net` builds it in torch;
:mod:`harness.norms.outcome_model` checks weights files against :func:`state_shapes` without
importing torch. Both import this module; it imports neither.
"""

from __future__ import annotations

from harness.norms.features import N_FEATURES

HIDDEN = 128
HEAD = 64
#: (P, V, C) = (ped_first, veh_first, collision) (:data:`harness.types.OUTCOME_CLASSES`).
N_CLASSES = 3


def state_shapes(hidden: int = HIDDEN, head: int = HEAD) -> dict[str, tuple[int, ...]]:
    """The state dict's tensor shapes of :class:`~harness.norms.outcome_net.OutcomeNet`
    (checking a weights file without building the network)."""
    g = 4 * hidden  # the LSTM's four gates
    shapes: dict[str, tuple[int, ...]] = {}
    for layer, inputs in ((0, N_FEATURES), (1, hidden)):
        shapes[f"lstm.weight_ih_l{layer}"] = (g, inputs)
        shapes[f"lstm.weight_hh_l{layer}"] = (g, hidden)
        shapes[f"lstm.bias_ih_l{layer}"] = (g,)
        shapes[f"lstm.bias_hh_l{layer}"] = (g,)
    shapes.update({"head.0.weight": (head, hidden), "head.0.bias": (head,),
                   "head.3.weight": (N_CLASSES, head), "head.3.bias": (N_CLASSES,)})
    return shapes
