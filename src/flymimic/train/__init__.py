"""Task-agnostic training: sequence datasets, objectives, the trainer, run folders, tuning.

config = load_config("run.yaml", ["--train.lr", "3e-4"])
result = train(config, "runs/my-run")             # one seed
summary = train_seeds(config, "runs/my-run")      # Algorithm 2: config.seeds seeds, keep best
policy = load_trained("runs/my-run")              # checkpoints/best with its normalisation
"""

from flymimic.train.checkpoints import TrainedModel, load_trained
from flymimic.train.config import ConfigError, RunConfig, load_config
from flymimic.train.data import Episode, LazyFrames, Normaliser, WindowDataset, slice_episodes
from flymimic.train.multiseed import train_seeds
from flymimic.train.objectives import OBJECTIVES, Objective, make_objective
from flymimic.train.tasks import TaskData, register_task
from flymimic.train.trainer import TrainResult, train

__all__ = [
    "OBJECTIVES",
    "ConfigError",
    "Episode",
    "LazyFrames",
    "Normaliser",
    "Objective",
    "RunConfig",
    "TaskData",
    "TrainResult",
    "TrainedModel",
    "WindowDataset",
    "load_config",
    "load_trained",
    "make_objective",
    "register_task",
    "slice_episodes",
    "train",
    "train_seeds",
]
