"""Controllers that misbehave on purpose, for the loop and the scenario runner to survive."""

from __future__ import annotations

import numpy as np


class NanController:
    def reset(self, goal: np.ndarray) -> None:
        self.k = 0

    def act(self, obs: np.ndarray, committed: np.ndarray, goal: np.ndarray, measured=None) -> np.ndarray:
        self.k += 1
        return np.full((8, 4), np.nan) if self.k > 5 else np.zeros((8, 4))


class RaisingController:
    def reset(self, goal: np.ndarray) -> None:
        pass

    def act(self, obs: np.ndarray, committed: np.ndarray, goal: np.ndarray, measured=None) -> np.ndarray:
        raise RuntimeError("the policy network blew up")
