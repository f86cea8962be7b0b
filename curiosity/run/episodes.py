"""Bookkeeping of finished episodes: the extrinsic return is for evaluation only, never for training."""

from __future__ import annotations

from collections import deque

import numpy as np

from curiosity.schema import (
    EPISODE_EXTRAS,
    EXT_EPISODES,
    EXT_LENGTH_MEAN,
    EXT_RETURN_BEST,
    EXT_RETURN_MEAN,
    EXT_RETURN_RECENT,
    env_metric,
)

RECENT = 100  # episodes averaged for return_mean / length_mean, as the reference's statlists


class EpisodeStats:
    def __init__(self):
        self.returns: deque[float] = deque(maxlen=RECENT)
        self.lengths: deque[int] = deque(maxlen=RECENT)
        self.best_return = float("-inf")
        self.count = 0
        self.visited: dict[str, set] = {}  # list-valued episode extras (e.g. visited_rooms), all-time union
        self.recent: dict[str, deque[float]] = {}  # numeric episode extras (e.g. the maze's success), recent episodes

    def add(self, episodes: list[dict]) -> dict[str, float]:
        """Record this update's finished episodes; returns this update's metrics (curiosity/schema.py)."""
        for ep in episodes:
            self.returns.append(float(ep["return"]))
            self.lengths.append(int(ep["length"]))
            self.best_return = max(self.best_return, float(ep["return"]))
            for key in EPISODE_EXTRAS:
                value = ep.get(key)
                if isinstance(value, (list, tuple, set)):
                    self.visited.setdefault(key, set()).update(value)
                elif isinstance(value, (int, float, np.number)):
                    self.recent.setdefault(key, deque(maxlen=RECENT)).append(float(value))
        self.count += len(episodes)
        metrics = {EXT_EPISODES: float(self.count)}
        if self.returns:
            metrics[EXT_RETURN_MEAN] = float(np.mean(self.returns))
            metrics[EXT_LENGTH_MEAN] = float(np.mean(self.lengths))
            metrics[EXT_RETURN_BEST] = self.best_return
        if episodes:
            metrics[EXT_RETURN_RECENT] = float(np.mean([ep["return"] for ep in episodes]))
        for key, values in self.visited.items():
            metrics[env_metric(key)] = float(len(values))
        for key, recent in self.recent.items():
            metrics[env_metric(key)] = float(np.mean(recent))
        return metrics

    def state_dict(self) -> dict:
        return {
            "returns": list(self.returns),
            "lengths": list(self.lengths),
            "best_return": self.best_return,
            "count": self.count,
            "visited": {k: sorted(v) for k, v in self.visited.items()},
            "recent": {k: list(v) for k, v in self.recent.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        self.returns = deque(state["returns"], maxlen=RECENT)
        self.lengths = deque(state["lengths"], maxlen=RECENT)
        self.best_return = state["best_return"]
        self.count = state["count"]
        self.visited = {k: set(v) for k, v in state["visited"].items()}
        # .get: checkpoints written before numeric extras existed have none
        self.recent = {k: deque(v, maxlen=RECENT) for k, v in state.get("recent", {}).items()}
