"""harness.norms: the outcome model (Supp. Note 6), game entropy and cumulative entropy, SVO
(Methods 4.3), coordination categories (Results 2.3) and the situation-dependent advantage.

Light modules are imported eagerly; the torch-based ones (:mod:`harness.norms.outcome_model`,
:mod:`harness.norms.training`) load on first attribute access.
"""

from harness.norms.advantage import (
    MARGIN_S,
    advantage_seconds,
    advantaged_role,
    factorial_advantage,
    opening_advantage,
)
from harness.norms.entropy import (
    PAPER_ENTROPY_THRESHOLD,
    cumulative_entropy,
    entropy_threshold,
    game_entropy,
    game_totals,
)
from harness.norms.features import (
    FEATURE_NAMES,
    WINDOW,
    Scaler,
    build_windows,
    features,
    sequence_window_indices,
    sequence_windows,
    state_features,
    window_indices,
)
from harness.norms.metrics import (
    FRAME_COLUMNS,
    RecordedOutcomes,
    augmented_fields,
    frames_table,
    write_frames_csv,
)
from harness.norms.svo import svo_angle, svo_angles

_LAZY = {
    "OutcomeModel": "harness.norms.outcome_model",
    "OutcomeNet": "harness.norms.outcome_model",
    "load_outcome_model": "harness.norms.outcome_model",
    "DEFAULT_MODEL_DIR": "harness.norms.outcome_model",
    "TEMPERATURE": "harness.norms.outcome_model",
    "softmax": "harness.norms.outcome_model",
    "train_outcome_model": "harness.norms.training",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'harness.norms' has no attribute {name!r}")


__all__ = [
    "FEATURE_NAMES", "FRAME_COLUMNS", "MARGIN_S", "PAPER_ENTROPY_THRESHOLD", "RecordedOutcomes",
    "Scaler", "WINDOW", "advantage_seconds", "advantaged_role", "augmented_fields",
    "build_windows", "cumulative_entropy", "entropy_threshold", "factorial_advantage",
    "features", "frames_table", "game_entropy", "game_totals", "opening_advantage",
    "sequence_window_indices", "sequence_windows", "state_features", "svo_angle", "svo_angles", "window_indices",
    "write_frames_csv", *_LAZY,
]
