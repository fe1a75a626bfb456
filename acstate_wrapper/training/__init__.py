"""Training: objectives (``objectives``), pairs from a trajectory (``pairs``), schedules
(``schedules``), held-out evaluation, early stopping and the memorisation check
(``evaluation``), and the loop that runs them (``trainer``)."""

from acstate_wrapper.training.trainer import TrainConfig, TrainResult, train

__all__ = ["TrainConfig", "TrainResult", "train"]
