"""The data folders, for the harness: the lookup itself lives in learner.paths, which the drone needs too."""

from learner.paths import data_dir

__all__ = ["data_dir"]
