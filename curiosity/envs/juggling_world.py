"""The paper's Roboschool Juggling rebuilt on PyBullet: one paddle, two balls, a table with walls.

The paper (its section on Roboschool) modified Roboschool's Pong to one paddle and two balls, a
2-D continuous action in 5 bins per dimension; that scene was never released (the authors' code has
only the two-paddle `roboenvs/joint_pong.py`, docs/authors-code.md §5.4). This one keeps that Pong's
physics clock (8 physics steps of 1/240 s per agent step: 30 agent steps per second) and its
control (the action is the paddle's target velocity per axis), and adds what one paddle needs to
juggle against:

- the table tilts gently towards the paddle (gravity has an in-plane part), so balls come back to it;
- walls on the far side and both long sides bounce balls back; the near side is open;
- a ball that passes the near edge is lost and re-served: placed at the far end at a random x, with a
  random velocity towards the paddle (the two balls start the same way, so neither is ever idle);
- an episode ends when `max_lost` balls have been lost, or after `max_episode_steps`.

Reward: the balls' new bounces on the paddle this step (the start of a ball-paddle contact; one
contact that lasts several physics steps is one bounce), as Roboschool Pong's `bounce_n` reward.
Observations: an 84x84 RGB frame from a camera behind and above the paddle, drawn by PyBullet's CPU
TinyRenderer (no display, no GPU). Registered as `curiosity/Juggling-v0` (Box actions, raw frames).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

TIMESTEP = 1 / 240  # seconds per physics step
HALF_WIDTH, HALF_LENGTH = 0.9, 1.2  # the table, metres: x across, y along (the paddle's edge at -y)
WALL = 0.05  # wall thickness and height
BALL_RADIUS, BALL_MASS = 0.05, 0.05
PADDLE_HALF = (0.15, 0.03, 0.05)  # half extents: 30 cm wide, 6 cm deep
PADDLE_ZONE = 0.6  # metres from the near edge the paddle may reach
PADDLE_SPEED, PADDLE_FORCE = 2.0, 200.0  # m/s at full command; N per axis
RESTITUTION = 0.9
COLOURS = {"table": (0.1, 0.35, 0.1, 1), "wall": (0.5, 0.5, 0.5, 1), "paddle": (1, 1, 1, 1),
           "balls": ((1, 0.15, 0.1, 1), (1, 0.9, 0.2, 1))}  # fmt: skip


class JugglingTable(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        tilt_degrees: float = 3.0,
        substeps: int = 8,
        max_lost: int = 3,
        max_episode_steps: int = 10_000,
        render_mode: str | None = None,
        size: int = 84,
    ):
        import pybullet
        from pybullet_utils import bullet_client

        self.tilt, self.substeps, self.max_lost, self.max_steps = tilt_degrees, substeps, max_lost, max_episode_steps
        self.render_mode, self.size = render_mode, size
        self.metadata = {**self.metadata, "render_fps": round(1 / (substeps * TIMESTEP))}
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Box(0, 255, (size, size, 3), np.uint8)
        self._pb = pybullet
        self._p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._build()
        self._view = self._p.computeViewMatrix([0, -HALF_LENGTH - 1.0, 1.9], [0, -0.1, 0], [0, 0, 1])
        self._proj = self._p.computeProjectionMatrixFOV(fov=55, aspect=1.0, nearVal=0.1, farVal=10.0)

    def _build(self) -> None:
        p = self._p
        g = 9.81
        p.setGravity(0, -g * math.sin(math.radians(self.tilt)), -g * math.cos(math.radians(self.tilt)))
        p.setTimeStep(TIMESTEP)

        def box(half, pos, colour):
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half)
            visual = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=colour)
            return p.createMultiBody(0, shape, visual, pos)

        w, length = HALF_WIDTH, HALF_LENGTH
        self.table = box([w + WALL, length + 0.3, 0.05], [0, -0.3, -0.05], COLOURS["table"])
        self.walls = [
            box([WALL / 2, length, WALL], [-w - WALL / 2, 0, WALL], COLOURS["wall"]),
            box([WALL / 2, length, WALL], [w + WALL / 2, 0, WALL], COLOURS["wall"]),
            box([w + WALL, WALL / 2, WALL], [0, length + WALL / 2, WALL], COLOURS["wall"]),
        ]
        self.paddle = self._make_paddle()
        sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=BALL_RADIUS)
        self.balls = [
            p.createMultiBody(
                BALL_MASS,
                sphere,
                p.createVisualShape(p.GEOM_SPHERE, radius=BALL_RADIUS, rgbaColor=c),
                [0, 0, BALL_RADIUS],
            )  # fmt: skip
            for c in COLOURS["balls"]
        ]
        for body in (self.table, *self.walls, *self.balls):
            # No friction: balls slide without spin, so a bounce depends on the paddle, not on a spin history.
            p.changeDynamics(body, -1, lateralFriction=0.0, rollingFriction=0.0, spinningFriction=0.0,
                             restitution=RESTITUTION, linearDamping=0.0, angularDamping=0.0)  # fmt: skip
        p.changeDynamics(self.paddle, 1, lateralFriction=0.0, restitution=RESTITUTION)
        p.setCollisionFilterPair(self.paddle, self.table, 1, -1, 0)

    def _make_paddle(self) -> int:
        """A fixed base with two prismatic joints (x, then y) carrying the paddle, like Roboschool Pong's sliders."""
        p = self._p
        half = list(PADDLE_HALF)
        centre_y = -HALF_LENGTH + PADDLE_ZONE / 2
        body = p.createMultiBody(
            baseMass=0,
            basePosition=[0, centre_y, PADDLE_HALF[2]],
            linkMasses=[0.1, 1.0],
            linkCollisionShapeIndices=[-1, p.createCollisionShape(p.GEOM_BOX, halfExtents=half)],
            linkVisualShapeIndices=[-1, p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=COLOURS["paddle"])],
            linkPositions=[[0, 0, 0], [0, 0, 0]],
            linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 1],
            linkJointTypes=[p.JOINT_PRISMATIC] * 2,
            linkJointAxis=[[1, 0, 0], [0, 1, 0]],
        )
        reach_x, reach_y = HALF_WIDTH - PADDLE_HALF[0], PADDLE_ZONE / 2 - PADDLE_HALF[1]
        for joint, reach in ((0, reach_x), (1, reach_y)):
            p.changeDynamics(body, joint, jointLowerLimit=-reach, jointUpperLimit=reach)
            p.setJointMotorControl2(body, joint, p.VELOCITY_CONTROL, targetVelocity=0, force=PADDLE_FORCE)
        return body

    # -- the game ------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        for joint in (0, 1):
            self._p.resetJointState(self.paddle, joint, 0.0, 0.0)
        for ball in self.balls:
            self._serve(ball)
        self._touching = [False] * len(self.balls)
        self.steps, self.lost, self.bounces = 0, 0, 0
        return self._frame(), self._info()

    def _serve(self, ball: int) -> None:
        rng = self.np_random
        x = rng.uniform(-HALF_WIDTH + 0.1, HALF_WIDTH - 0.1)
        self._p.resetBasePositionAndOrientation(ball, [x, HALF_LENGTH - 0.15, BALL_RADIUS], [0, 0, 0, 1])
        self._p.resetBaseVelocity(ball, [rng.uniform(-0.6, 0.6), rng.uniform(-1.0, -0.4), 0], [0, 0, 0])

    def step(self, action):
        command = np.clip(np.asarray(action, np.float64).reshape(2), -1.0, 1.0) * PADDLE_SPEED
        for joint in (0, 1):
            self._p.setJointMotorControl2(self.paddle, joint, self._pb.VELOCITY_CONTROL,
                                          targetVelocity=float(command[joint]), force=PADDLE_FORCE)  # fmt: skip
        new_bounces = 0
        for _ in range(self.substeps):
            self._p.stepSimulation()
            new_bounces += self._count_bounces()
        for ball in self.balls:
            if self.ball_position(ball)[1] < -HALF_LENGTH - BALL_RADIUS:
                self.lost += 1
                self._serve(ball)
        self.steps += 1
        self.bounces += new_bounces
        terminated = self.lost >= self.max_lost
        truncated = not terminated and self.steps >= self.max_steps
        return self._frame(), float(new_bounces), terminated, truncated, self._info()

    def _count_bounces(self) -> int:
        count = 0
        for i, ball in enumerate(self.balls):
            touching = bool(self._p.getContactPoints(bodyA=ball, bodyB=self.paddle, linkIndexB=1))
            count += touching and not self._touching[i]
            self._touching[i] = touching
        return count

    def _info(self) -> dict:
        return {"bounces": self.bounces, "lost": self.lost}

    def ball_position(self, ball: int) -> tuple[float, float, float]:
        return self._p.getBasePositionAndOrientation(ball)[0]

    def paddle_position(self) -> tuple[float, float]:
        """The paddle's centre on the table (x, y)."""
        return self._p.getLinkState(self.paddle, 1)[0][:2]

    def _frame(self) -> np.ndarray:
        _, _, rgba, _, _ = self._p.getCameraImage(
            self.size, self.size, self._view, self._proj, shadow=0,
            renderer=self._pb.ER_TINY_RENDERER, flags=self._pb.ER_NO_SEGMENTATION_MASK,
        )  # fmt: skip
        return np.asarray(rgba, np.uint8).reshape(self.size, self.size, 4)[:, :, :3].copy()

    def render(self):
        return self._frame()

    def close(self) -> None:
        if self._p is not None:
            self._p.disconnect()
            self._p = None  # type: ignore[assignment]
