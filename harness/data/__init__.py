"""harness.data: the trajectory data format, loaders, verification, summaries and keyframes."""

from harness.data.dataset import (
    FRAME_COLUMNS,
    FRAME_OPTIONAL,
    GAME_COLUMNS,
    GAME_OPTIONAL,
    Dataset,
    dataset_from_actions,
    random_policy_dataset,
)
from harness.data.io import DataFormatError, load_dataset, read_info, write_dataset
from harness.data.keyframes import (
    Keyframe,
    KeyframeCandidates,
    KeyframeShortageError,
    extract_candidates,
    keyframe_id,
    keyframe_order,
    read_keyframes,
    sample_keyframes,
    write_keyframes,
)
from harness.data.summary import (
    ChiSquareResult,
    GameTable,
    Mismatch,
    PopulationSummary,
    VerifyReport,
    condition_levels,
    contingency_test,
    game_table,
    population_summary,
    verify_dataset,
)

__all__ = [
    "ChiSquareResult", "DataFormatError", "Dataset", "FRAME_COLUMNS", "FRAME_OPTIONAL",
    "GAME_COLUMNS", "GAME_OPTIONAL", "GameTable", "Keyframe", "KeyframeCandidates",
    "KeyframeShortageError", "Mismatch", "PopulationSummary", "VerifyReport",
    "condition_levels", "contingency_test", "dataset_from_actions", "extract_candidates",
    "game_table", "keyframe_id", "keyframe_order", "load_dataset", "population_summary",
    "random_policy_dataset", "read_info", "read_keyframes", "sample_keyframes",
    "verify_dataset", "write_dataset", "write_keyframes",
]
