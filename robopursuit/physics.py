"""Stage 1 — physics: desired velocities → new true positions and velocities (pymunk).

Disk robots are dynamic circles; walls, obstacles and the arena border are static shapes.
Each control step runs `substeps` fixed physics steps. In every substep each robot's motors
apply the force that would reach its desired velocity within the motor time constant,
bounded by its largest force, and the speed is then clamped to the robot's current top
speed. Robots collide with walls but pass through one another: as in Pac-Man, contact
between robots is what the game reads as a capture, not something to bounce off.

This is the only module that imports pymunk; it hands out plain arrays.
"""

from __future__ import annotations

import numpy as np
import pymunk

from robopursuit.world import World

_WALL_CATEGORY = 0b10
_ROBOT_CATEGORY = 0b01
#: Contact penetration the solver leaves alone, in metres (pymunk's default of 0.1 is
#: made for pixels, not metres).
_COLLISION_SLOP_M = 0.002


class Physics:
    """The pymunk space of one world.

    Args:
        world: the validated world.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        self.dt_s = world.physics.control_dt_s
        self.substeps = world.substeps
        self._sub_dt = self.dt_s / self.substeps
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = world.physics.damping
        space.collision_slop = _COLLISION_SLOP_M
        space.iterations = 10
        self.space = space
        self._add_walls()

        robot_filter = pymunk.ShapeFilter(group=1, categories=_ROBOT_CATEGORY)
        self.bodies: list[pymunk.Body] = []
        for robot in world.robots:
            body = pymunk.Body(robot.mass_kg, pymunk.moment_for_circle(
                robot.mass_kg, 0.0, robot.radius_m))
            body.position = robot.start_m
            shape = pymunk.Circle(body, robot.radius_m)
            shape.filter = robot_filter
            shape.elasticity = world.physics.wall_elasticity
            shape.friction = world.physics.wall_friction
            space.add(body, shape)
            self.bodies.append(body)
        self.mass_kg = np.array([r.mass_kg for r in world.robots])
        self.max_force_n = np.array([r.max_force_n for r in world.robots])
        self._tau = world.physics.motor_time_constant_s
        self._position = np.zeros((world.n_robots, 2))
        self._velocity = np.zeros((world.n_robots, 2))
        self.reset()

    def _add_walls(self) -> None:
        arena = self.world.arena
        static = self.space.static_body
        shapes: list[pymunk.Shape] = []
        w, h, t = arena.width_m, arena.height_m, max(arena.wall_thickness_m, 0.2)
        # The border is a ring of thick boxes just outside the arena, so a robot pushed hard
        # against it meets a full box rather than a thin segment.
        for x0, y0, x1, y1 in ((-t, -t, w + t, 0.0), (-t, h, w + t, h + t),
                               (-t, 0.0, 0.0, h), (w, 0.0, w + t, h)):
            shapes.append(pymunk.Poly.create_box_bb(static, pymunk.BB(x0, y0, x1, y1)))
        for x0, y0, x1, y1 in arena.wall_boxes_m:
            shapes.append(pymunk.Poly.create_box_bb(static, pymunk.BB(x0, y0, x1, y1)))
        for x0, y0, x1, y1 in arena.wall_segments_m:
            shapes.append(pymunk.Segment(static, (x0, y0), (x1, y1), arena.wall_thickness_m / 2))
        for poly in arena.obstacles_m:
            shapes.append(pymunk.Poly(static, [tuple(p) for p in poly]))
        wall_filter = pymunk.ShapeFilter(categories=_WALL_CATEGORY)
        for s in shapes:
            s.filter = wall_filter
            s.elasticity = self.world.physics.wall_elasticity
            s.friction = self.world.physics.wall_friction
        self.space.add(*shapes)

    def reset(self) -> None:
        """Every robot back at its start, at rest."""
        for body, robot in zip(self.bodies, self.world.robots, strict=True):
            self.place(self.bodies.index(body), np.asarray(robot.start_m))
        self._read()

    def place(self, index: int, position_m: np.ndarray) -> None:
        """Teleport one robot (e.g. a scared pursuer eaten and respawned) and stop it."""
        body = self.bodies[index]
        body.position = (float(position_m[0]), float(position_m[1]))
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(body)
        self._position[index] = position_m
        self._velocity[index] = 0.0

    def step(self, desired_velocity_mps: np.ndarray, max_speed_mps: np.ndarray) -> None:
        """Advance one control step.

        Args:
            desired_velocity_mps: (N, 2) what each robot's controller asks for.
            max_speed_mps: (N,) each robot's top speed now (scared pursuers are slower).
        """
        desired = np.asarray(desired_velocity_mps, dtype=float)
        speed = np.hypot(desired[:, 0], desired[:, 1])
        too_fast = speed > max_speed_mps
        if too_fast.any():
            desired = desired.copy()
            desired[too_fast] *= (max_speed_mps[too_fast] / speed[too_fast])[:, None]
        gain = self.mass_kg / self._tau
        limit = max_speed_mps.tolist()
        bodies = self.bodies
        for _ in range(self.substeps):
            force = (desired - self._velocity) * gain[:, None]
            norm = np.hypot(force[:, 0], force[:, 1])
            over = norm > self.max_force_n
            if over.any():
                force[over] *= (self.max_force_n[over] / norm[over])[:, None]
            for body, (fx, fy) in zip(bodies, force.tolist(), strict=True):
                body.force = (fx, fy)
            self.space.step(self._sub_dt)
            for body, vmax in zip(bodies, limit, strict=True):
                v = body.velocity
                if v.length > vmax:
                    body.velocity = v.scale_to_length(vmax)
            self._read()

    def _read(self) -> None:
        for i, body in enumerate(self.bodies):
            p, v = body.position, body.velocity
            self._position[i, 0], self._position[i, 1] = p.x, p.y
            self._velocity[i, 0], self._velocity[i, 1] = v.x, v.y

    @property
    def positions_m(self) -> np.ndarray:
        """(N, 2) true positions (a copy)."""
        return self._position.copy()

    @property
    def velocities_mps(self) -> np.ndarray:
        """(N, 2) true velocities (a copy)."""
        return self._velocity.copy()
