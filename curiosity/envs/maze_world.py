"""The 9-room maze and its noisy TV as plain Gymnasium envs on Farama MiniWorld (an OpenGL renderer).

Nothing imports this module until a maze is validated or built: importing pyglet opens an OpenGL
context (its hidden "shadow window"). `curiosity.envs.maze` registers the class as Gymnasium ids.

Layout: 3x3 square rooms, numbered 1..9 row by row from the north-west corner, every pair of
neighbouring rooms joined by a doorway in the middle of their shared wall; each room has its own
wall texture, so that a first-person view can tell rooms apart. The agent starts at a random spot
and heading in room 1; the goal, a red box, stands in the middle of room 9, the room furthest away.
The TV is a picture frame on the west wall of room 1 (the start room), so an agent meets it first.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import pyglet

# Without a display, pyglet renders through EGL (Mesa's llvmpipe on a CPU machine): an option it reads
# when its other modules load, below. A user's own PYGLET_HEADLESS (pyglet reads it itself) wins.
if not os.environ.get("DISPLAY") and "PYGLET_HEADLESS" not in os.environ:
    pyglet.options["headless"] = True

import miniworld  # noqa: E402 (after pyglet's options)
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402
from miniworld.entity import Box, ImageFrame  # noqa: E402
from miniworld.miniworld import MiniWorldEnv  # noqa: E402
from miniworld.opengl import Texture  # noqa: E402
from miniworld.utils import get_file_path  # noqa: E402
from pyglet import gl  # noqa: E402

GRID = 3
WALL_TEXTURES = (
    "brick_wall", "concrete", "wood", "marble", "stucco", "drywall", "cinder_blocks", "wood_planks", "metal_grill"
)  # fmt: skip
# The TV's channels: the portraits MiniWorld ships (a fixed set of 82 pictures).
CHANNELS = tuple(sorted(p.stem for p in (Path(miniworld.__file__).parent / "textures" / "portraits").glob("*.png")))
VIDEO_SIZE = 256
FORWARD, LEFT, RIGHT, NOOP, TV = range(5)  # the paper's four actions, then the TV's


class TVScreen(ImageFrame):
    """A picture frame whose picture can change: drawn every frame, not baked into the static scene."""

    @property
    def is_static(self):
        return False


def rgba_bytes(image: pyglet.image.ImageData) -> bytes:
    """What `image.get_data("RGBA", width * 4)` returns (a missing channel is the first one, as pyglet
    fills it), converted by numpy: pyglet 1.5 swizzles with a regex substitution per pixel, seconds
    for each of MiniWorld's textures, a dozen of which every process that builds a maze loads."""
    fmt, pitch = image.format, image.pitch
    rows = np.frombuffer(image.get_data(fmt, pitch), np.uint8).reshape(image.height, abs(pitch))  # as decoded
    pixels = rows[:, : image.width * len(fmt)].reshape(image.height, image.width, len(fmt))  # rows may be padded
    if pitch < 0:  # top row first: RGBA at a positive pitch runs from the bottom row
        pixels = pixels[::-1]
    return np.ascontiguousarray(pixels[..., [fmt.index(c) if c in fmt else 0 for c in "RGBA"]]).tobytes()


def load_texture(path: str) -> pyglet.image.Texture:
    """miniworld.opengl.Texture.load, with the RGBA pixels of `rgba_bytes`."""
    image = pyglet.image.load(path)
    tex = image.get_texture()
    gl.glEnable(tex.target)
    gl.glBindTexture(tex.target, tex.id)
    data = image.get_image_data()
    gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, gl.GL_RGB, data.width, data.height, 0, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE,
                    rgba_bytes(data))  # fmt: skip
    gl.glHint(gl.GL_GENERATE_MIPMAP_HINT, gl.GL_NICEST)
    gl.glGenerateMipmap(gl.GL_TEXTURE_2D)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_LINEAR)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_LINEAR_MIPMAP_LINEAR)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
    return tex


def cached_texture(path: str, name: str) -> Texture:
    """The texture at `path` in MiniWorld's own cache (where Texture.get looks first), loaded by `load_texture`."""
    if path not in Texture.tex_cache:
        Texture.tex_cache[path] = Texture(load_texture(path), name)
    return Texture.tex_cache[path]


def _channel_texture(name: str) -> Texture:
    return cached_texture(str(Path(miniworld.__file__).parent / "textures" / "portraits" / f"{name}.png"), name)


def _cache_textures(names: set[str]) -> None:
    """Every file Texture.get may pick for these names (its domain randomisation), ahead of it."""
    for name in names:
        for i in range(1, 10):
            path = get_file_path("textures", f"{name}_{i}", "png")
            if not os.path.exists(path):
                break
            cached_texture(path, name)


class NineRoomMaze(MiniWorldEnv):
    """Discrete(4) (forward, turn left 15 deg, turn right 15 deg, no-op), or Discrete(5) with `tv=True`
    (the fifth action shows a channel drawn uniformly at random). Reward +1 on reaching the goal,
    which ends the episode; 0 otherwise. info: `room` (1..9), `tv_presses` so far."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(
        self,
        room_size: float = 6.0,
        doorway: float = 1.5,
        tv: bool = False,
        max_episode_steps: int = 3000,
        obs_size: int = 84,
        render_mode: str | None = None,
    ):
        if room_size < 3 or not 0.9 <= doorway <= room_size - 1:
            raise ValueError(f"room_size={room_size} must be >= 3 and doorway={doorway} in [0.9, room_size - 1]")
        self.room_size, self.doorway, self.tv = float(room_size), float(doorway), bool(tv)
        self.gap = 1.0  # wall thickness: the doorways are 1 m deep
        self.tv_presses = 0
        with contextlib.redirect_stdout(io.StringIO()):  # MiniWorld prints each multisampling fallback
            super().__init__(
                max_episode_steps=max_episode_steps,
                obs_width=obs_size,
                obs_height=obs_size,
                window_width=VIDEO_SIZE,
                window_height=VIDEO_SIZE,
                render_mode=render_mode,
            )
        self.action_space = spaces.Discrete(5 if tv else 4)

    def room_bounds(self, number: int) -> tuple[float, float, float, float]:
        """(min_x, max_x, min_z, max_z) of room `number` (1..9); row 0 is the north (min z) row."""
        row, col = divmod(number - 1, GRID)
        pitch = self.room_size + self.gap
        return col * pitch, col * pitch + self.room_size, row * pitch, row * pitch + self.room_size

    def _gen_world(self):
        self.maze_rooms = []
        for number in range(1, GRID * GRID + 1):
            min_x, max_x, min_z, max_z = self.room_bounds(number)
            self.maze_rooms.append(self.add_rect_room(min_x, max_x, min_z, max_z, wall_tex=WALL_TEXTURES[number - 1]))
        half = self.doorway / 2
        for number, room in enumerate(self.maze_rooms, start=1):
            min_x, max_x, min_z, max_z = self.room_bounds(number)
            mid_x, mid_z = (min_x + max_x) / 2, (min_z + max_z) / 2
            if number % GRID:  # east neighbour
                self.connect_rooms(room, self.maze_rooms[number], min_z=mid_z - half, max_z=mid_z + half, max_y=2.2)
            if number <= GRID * (GRID - 1):  # south neighbour
                self.connect_rooms(
                    room, self.maze_rooms[number + GRID - 1], min_x=mid_x - half, max_x=mid_x + half, max_y=2.2
                )
        # Before the first place_entity, which builds every room's static data and so loads its textures.
        _cache_textures({r.wall_tex_name for r in self.rooms} | {r.floor_tex_name for r in self.rooms}
                        | {r.ceil_tex_name for r in self.rooms} | ({"white"} if self.tv else set()))  # fmt: skip
        goal_x, _, goal_z, _ = self.room_bounds(GRID * GRID)
        centre = self.room_size / 2
        self.goal = self.place_entity(Box(color="red"), pos=np.array([goal_x + centre, 0, goal_z + centre]), dir=0.0)
        self.screen = None
        if self.tv:
            _, _, min_z, max_z = self.room_bounds(1)
            self.screen = TVScreen(pos=[0.02, 1.4, (min_z + max_z) / 2], dir=0.0, tex_name="white", width=1.6)
            self.screen.tex = _channel_texture(CHANNELS[0])
            self.entities.append(self.screen)
        self.place_agent(room=self.maze_rooms[0])

    def room_of(self, pos) -> int | None:
        """The room (1..9) a point is in; None in a doorway."""
        for number, room in enumerate(self.maze_rooms, start=1):
            if room.point_inside(pos):
                return number
        return None

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self.tv_presses = 0
        self.room = 1
        return obs, {"room": self.room, "tv_presses": 0}

    def step(self, action):
        action = int(action)
        if not 0 <= action < self.action_space.n:
            raise ValueError(f"action {action} outside Discrete({self.action_space.n})")
        if action == TV:
            self.tv_presses += 1
            self.screen.tex = _channel_texture(CHANNELS[int(self.np_random.integers(len(CHANNELS)))])
        # MiniWorld's own action numbers; NOOP and TV only advance time (and render).
        inner = {FORWARD: self.actions.move_forward, LEFT: self.actions.turn_left, RIGHT: self.actions.turn_right}
        obs, reward, terminated, truncated, _ = super().step(inner.get(action, -1))
        self.room = self.room_of(self.agent.pos) or self.room
        reward = 0.0
        if self.near(self.goal):
            reward, terminated, truncated = 1.0, True, False
        return obs, reward, terminated, truncated, {"room": self.room, "tv_presses": self.tv_presses}

    def render(self):
        """The agent's view at VIDEO_SIZE pixels (for gameplay videos)."""
        return self.render_obs(self.vis_fb) if self.render_mode == "rgb_array" else None
