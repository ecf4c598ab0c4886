"""harness.stats: permutation tests, bootstrap CIs, Holm correction, significance marks,
baseline / ablation comparisons and behavioural summaries (Fig. 2, Fig. 5a, Fig. S9)."""

from harness.stats.behaviour import (
    CLASSES,
    TransitionMatrix,
    UsageSummary,
    action_shares,
    group_by_agent,
    human_action_shares,
    transition_matrix,
    usage_summary,
    violation_rate,
)
from harness.stats.comparisons import (
    ABLATION_EDGES,
    ABLATION_LABELS,
    ABLATION_ORDER,
    METRIC_LABELS,
    METRICS,
    Comparison,
    ablation_comparisons,
    ablation_edges_present,
    apply_holm,
    compare_scores,
    compare_to_baseline,
    scores_by_agent,
)
from harness.stats.permutation import (
    N_RESAMPLES,
    PermutationResult,
    bootstrap_ci,
    paired_permutation_test,
    unpaired_permutation_test,
)
from harness.stats.significance import arrow, holm, mark, stars

__all__ = [
    "ABLATION_EDGES", "ABLATION_LABELS", "ABLATION_ORDER", "CLASSES", "METRICS", "METRIC_LABELS",
    "N_RESAMPLES", "Comparison", "PermutationResult", "TransitionMatrix", "UsageSummary",
    "ablation_comparisons", "ablation_edges_present", "action_shares", "apply_holm", "arrow",
    "bootstrap_ci", "compare_scores", "compare_to_baseline", "group_by_agent", "holm",
    "human_action_shares", "mark", "paired_permutation_test", "scores_by_agent", "stars",
    "transition_matrix", "unpaired_permutation_test", "usage_summary",
    "violation_rate",
]
