"""curiosity/run/episodes.py: finished episodes' returns and extras, as the trainer logs them."""

from __future__ import annotations

from curiosity.run.episodes import EpisodeStats


def test_numeric_episode_extras_are_averaged_and_lists_are_pooled():
    stats = EpisodeStats()
    stats.add([{"return": 1.0, "length": 9, "success": 1.0, "visited_rooms": [1, 2]}])
    metrics = stats.add([{"return": 0.0, "length": 9, "success": 0.0, "visited_rooms": [1, 4]}])
    assert metrics["env/success"] == 0.5 and metrics["env/visited_rooms"] == 3.0
    restored = EpisodeStats()
    restored.load_state_dict(stats.state_dict())
    assert restored.add([])["env/success"] == 0.5


def test_only_the_schemas_episode_extras_are_logged_not_the_records_other_keys():
    stats = EpisodeStats()
    metrics = stats.add([{"return": 2.0, "length": 5, "env": 3, "bounces": 4.0, "lives": 2}])  # the env's index
    assert metrics["env/bounces"] == 4.0 and metrics["ext/return_mean"] == 2.0
    assert not [k for k in metrics if k.startswith("env/") and k != "env/bounces"]  # no env/env, no env/lives
