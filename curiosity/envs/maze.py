"""The paper's 3-D maze (9 rooms, a terminal reward) and its noisy TV, on Farama MiniWorld.

The paper's maze was built in Unity and never released (docs/authors-code.md §5.5); the world
itself is curiosity/envs/maze_world.py. Wrappers, innermost first: the world renders the agent's
view at 84x84 RGB -> repeat `frame_skip` steps, keep the last -> grayscale (no resize needed) ->
stack of 4, as the nearest public glue code for the Unity maze (exploration-by-disagreement
`wrappers.py`, `make_unity_maze`). The world's own time limit ends episodes.

Registered as Gymnasium ids too: `gymnasium.make("curiosity/Maze-v0")` (or `curiosity/MazeTV-v0`)
gives the raw world after `import curiosity.envs`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import gymnasium as gym

from curiosity.config import ConfigError, EnvConfig
from curiosity.envs.checks import at_least
from curiosity.envs.wrappers import FrameSkip, FrameStack, ProcessFrame84
from curiosity.schema import ROOMS_PER_EPISODE, SUCCESS, TV_PRESSES, VISITED_ROOMS


@dataclass
class MazeConfig(EnvConfig):
    """The paper's 9-room 3-D maze with a terminal reward, on MiniWorld (curiosity/envs/maze.py)."""

    kind: str = "maze"
    tv: bool = False  # the noisy TV: a fifth action shows a random picture on a wall of the start room
    room_size: float = 6.0  # metres per side of each of the 3x3 rooms (a forward step is 0.15 m)
    doorway: float = 1.5  # metres: the width of the openings between neighbouring rooms
    max_episode_steps: int = 3000  # the "big" Unity maze's limit in the nearest public glue code


WORLD = "curiosity.envs.maze_world:NineRoomMaze"
GYM_IDS = {"curiosity/Maze-v0": {}, "curiosity/MazeTV-v0": {"tv": True}}
for _id, _kwargs in GYM_IDS.items():
    if _id not in gym.registry:
        gym.register(_id, entry_point=WORLD, kwargs=_kwargs, disable_env_checker=True)

RENDERER_FIX = (
    "MiniWorld renders with OpenGL: headless through EGL (Mesa; `bash install.sh` installs libegl1, "
    "libegl-mesa0, libgl1-mesa-dri and libglu1-mesa where they are missing), or on a display "
    "(DISPLAY set, e.g. under `xvfb-run -a`)"
)


def validate(cfg: MazeConfig) -> None:
    if cfg.room_size < 3 or not 0.9 <= cfg.doorway <= cfg.room_size - 1:
        raise ConfigError(
            f"env.room_size={cfg.room_size} must be >= 3 and env.doorway={cfg.doorway} within "
            f"[0.9, room_size - 1] (the agent is 0.8 m wide)"
        )
    at_least(cfg, max_episode_steps=1)
    check_renderer()


@functools.cache  # once a process: a renderer that started once starts again (a failure is not cached)
def check_renderer() -> None:
    """Build one small world now, so that a renderer that cannot start fails before training starts."""
    try:
        from curiosity.envs.maze_world import NineRoomMaze  # imports pyglet, which opens a GL context

        NineRoomMaze(room_size=3, doorway=1, max_episode_steps=1).close()
    except ImportError as err:
        raise ConfigError(f"env=maze needs miniworld ({err}); run `bash install.sh`") from None
    except Exception as err:  # pyglet's own types: NoSuchDisplayException, EGL errors, GLException
        raise ConfigError(f"the 3-D renderer could not start ({type(err).__name__}: {err}). {RENDERER_FIX}") from None


def label(cfg: MazeConfig) -> str:
    return "MazeTV" if cfg.tv else "Maze"


class MazeStats(gym.Wrapper):
    """Per episode: success (the goal reached), the rooms visited and, with the TV, its presses.

    Numeric values are averaged over recent episodes (env/success is the success rate); the
    visited_rooms list is the union over the whole run, as Montezuma's."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._rooms: set[int] = set()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._rooms = {info["room"]}
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._rooms.add(info["room"])
        extra = {
            SUCCESS: float(terminated),
            ROOMS_PER_EPISODE: len(self._rooms),
            VISITED_ROOMS: sorted(self._rooms),
        }
        if self.env.unwrapped.tv:
            extra[TV_PRESSES] = info["tv_presses"]  # the world's own count (maze_world.py)
        info["episode_extra"] = extra
        return obs, reward, terminated, truncated, info


def make_env(cfg: MazeConfig, render_mode: str | None = None) -> gym.Env:
    from curiosity.envs.maze_world import NineRoomMaze

    env: gym.Env = NineRoomMaze(
        room_size=cfg.room_size,
        doorway=cfg.doorway,
        tv=cfg.tv,
        max_episode_steps=cfg.max_episode_steps,
        render_mode=render_mode,
    )
    env = MazeStats(env)
    if cfg.frame_skip > 1:
        env = FrameSkip(env, cfg.frame_skip)
    env = ProcessFrame84(env, crop=False)
    return FrameStack(env)
