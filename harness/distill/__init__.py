"""harness.distill: distilled students and imitation agents (Supp. Note 5, Methods 4.4).

Decisions from a run's decision log (:mod:`harness.distill.from_run`) or from recorded games
(:mod:`harness.distill.from_data`) in one data-set format (:mod:`harness.distill.dataset`);
training (:mod:`harness.distill.train`) and evaluation (:mod:`harness.distill.evaluate`). The
trained student plays as ``student:<dir>`` (:mod:`harness.policies.student`). docs/distill.md.
"""

from harness.distill.dataset import (
    DistillDataError,
    DistillDataset,
    load_distill_dataset,
    load_distill_datasets,
)
from harness.distill.evaluate import evaluate_student
from harness.distill.from_data import TARGET_HORIZON, dataset_from_data, parse_categories
from harness.distill.from_run import RunExtraction, dataset_from_run, run_data_hash
from harness.distill.train import TrainResult, split_by_game, train_student

__all__ = [
    "DistillDataError", "DistillDataset", "RunExtraction", "TARGET_HORIZON", "TrainResult",
    "dataset_from_data", "dataset_from_run", "evaluate_student", "load_distill_dataset",
    "load_distill_datasets", "parse_categories", "run_data_hash", "split_by_game",
    "train_student",
]
