"""Stage 1 — physics: desired velocities → new true positions and velocities (pymunk).

Disk robots are dynamic circles; walls, obstacles and the arena border are static shapes.
Each control step runs `substeps` fixed physics steps. Each robot's motors apply, for the
whole control step, the force that would reach its desired velocity within the motor time
constant, bounded by its largest force; the speed is then clamped to the robot's current
top speed. Chipmunk has no continuous collision detection and resolves a contact only
once shapes overlap, so a robot can sink into a wall by up to one substep's travel; the
automatic substep count keeps that travel within a quarter of the smallest radius.

Robots collide with walls but pass through one another: as in Pac-Man, contact
between robots is what the game reads as a capture, not something to bounce off.

This is the only module that imports pymunk; it hands out plain arrays.
"""

from __future__ import annotations

import numpy as np
import pymunk
from pymunk import batch

from robopursuit.compiling import njit
from robopursuit.world import World

_WALL_CATEGORY = 0b10
_ROBOT_CATEGORY = 0b01
#: Contact penetration the solver leaves alone, in metres (pymunk's default of 0.1 is
#: made for pixels, not metres).
_COLLISION_SLOP_M = 0.002
_SOLVER_ITERATIONS = 5
_STATE_FIELDS = batch.BodyFields.POSITION | batch.BodyFields.VELOCITY



def empty_space(world: World) -> pymunk.Space:
    """A pymunk space set up as every world's is (no gravity, the world's damping, the
    collision slop and solver iterations), with nothing in it yet; `Physics` and the
    batched physics both build on it."""
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = world.physics.damping
    space.collision_slop = _COLLISION_SLOP_M
    # Robots touch only static walls (they pass through each other): no stacks, at most
    # two contacts at a corner, which a few solver iterations settle. Chipmunk's default
    # of 10 is for stacking.
    space.iterations = _SOLVER_ITERATIONS
    return space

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
        tau = world.physics.motor_time_constant_s
        # Force per m/s of velocity error, and the motors' limit, (N,) each.
        self._gain = np.array([r.mass_kg / tau for r in world.robots])
        self._max_force = np.array([r.max_force_n for r in world.robots])
        self._position = np.zeros((world.n_robots, 2))
        self._velocity = np.zeros((world.n_robots, 2))
        self.reset()

    def _build(self) -> None:
        """A new pymunk space with the walls, and every robot at its start, at rest."""
        world = self.world
        space = empty_space(world)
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
        self._force_buffer = batch.Buffer()
        self._state_buffer = batch.Buffer()
        # Batch calls address every body of the space (the static one too) in the space's
        # own order, which is fixed once the bodies are added: find our robots' rows.
        ids = batch.Buffer()
        batch.get_space_bodies(space, batch.BodyFields.BODY_ID, ids)
        row_of = {int(i): k for k, i in enumerate(np.frombuffer(ids.int_buf(), dtype=np.int64))}
        self._rows = np.array([row_of[b.id] for b in self.bodies])
        # They are the first rows, in order, in every bundled world: then `_read` takes them
        # as a view (0.15 µs) rather than by fancy indexing (0.8 µs, every step).
        first = int(self._rows[0])
        in_order = np.array_equal(self._rows, np.arange(first, first + len(self._rows)))
        self._read_rows: slice | np.ndarray = (slice(first, first + len(self._rows))
                                               if in_order else self._rows)
        self._forces = np.zeros((len(row_of), 2))
        for index, robot in enumerate(world.robots):
            self._place(index, np.asarray(robot.start_m))
        self._read()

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
        """Every robot back at its start, at rest, in a new pymunk space.

        A new space, not the last episode's with the robots moved back: Chipmunk keeps
        state between steps that it does not expose (cached contacts, and each body's
        bias velocity from the last contact correction, applied on its next step), so
        an episode would depend on how the one before ended.
        """
        self._build()
        #: What happened since the reset, to replay in a copy (see `__getstate__`).
        self._history: list[tuple[str, tuple[object, ...]]] = []

    def place(self, index: int, position_m: np.ndarray) -> None:
        """Teleport one robot (e.g. a scared pursuer eaten and respawned) and stop it."""
        position_m = np.array(position_m, dtype=np.float64)
        self._history.append(("place", (index, position_m)))
        self._place(index, position_m)

    def _place(self, index: int, position_m: np.ndarray) -> None:
        body = self.bodies[index]
        body.position = (float(position_m[0]), float(position_m[1]))
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(body)
        self._position[index] = position_m
        self._velocity[index] = 0.0

    def __getstate__(self) -> dict[str, object]:
        """The world and what happened since the reset; a copy replays it.

        pymunk's own copy of a space (pickling it) restores positions, velocities and
        cached contacts but not each body's bias velocity (Chipmunk's contact correction,
        applied on the body's next step and not readable through pymunk), so a copied
        space touching a wall drifts on its first step (by up to 4 mm in a test). The
        `pymunk.batch.Buffer`s do not pickle at all. Replaying the episode's commands in
        a new space gives the same state bit for bit: Chipmunk is deterministic and
        every episode starts from a new space.
        """
        return {"world": self.world, "history": self._history}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__init__(state["world"])  # type: ignore[misc]
        replay = {"step": self.step, "place": self.place}
        for what, args in state["history"]:  # type: ignore[attr-defined]
            replay[what](*args)

    def step(self, desired_velocity_mps: np.ndarray, max_speed_mps: np.ndarray) -> None:
        """Advance one control step.

        Args:
            desired_velocity_mps: (N, 2) what each robot's controller asks for.
            max_speed_mps: (N,) each robot's top speed now (scared pursuers are slower).
        """
        desired = np.array(desired_velocity_mps, dtype=np.float64)
        limit = np.array(max_speed_mps, dtype=np.float64)
        self._history.append(("step", (desired, limit)))
        _motor_forces(desired, self._velocity,
                      limit, self._gain, self._max_force, self._rows, self._forces)
        # The motor command is held for the whole control step (a zero-order hold, as a
        # controller running at the control rate gives). Chipmunk clears forces after every
        # step, so it is re-applied each substep, for all bodies in one batch call.
        self._force_buffer.set_float_buf(self._forces.tobytes())
        for _ in range(self.substeps):
            batch.set_space_bodies(self.space, batch.BodyFields.FORCE, self._force_buffer)
            self.space.step(self._sub_dt)
        self._read()
        # Under a held force the velocity only moves towards a desired velocity that is
        # within the limit, so only a collision can push it over: clamp once, at the end.
        for k in _over_limit(self._velocity, limit):
            body = self.bodies[k]
            body.velocity = body.velocity.scale_to_length(float(limit[k]))
            self._velocity[k] = tuple(body.velocity)

    def _read(self) -> None:
        self._state_buffer.clear()
        batch.get_space_bodies(self.space, _STATE_FIELDS, self._state_buffer)
        state = np.frombuffer(self._state_buffer.float_buf(), dtype=np.float64).reshape(-1, 4)
        mine = state[self._read_rows]
        self._position[:] = mine[:, :2]
        self._velocity[:] = mine[:, 2:]

    @property
    def positions_m(self) -> np.ndarray:
        """(N, 2) true positions (a copy)."""
        return self._position.copy()

    @property
    def velocities_mps(self) -> np.ndarray:
        """(N, 2) true velocities (a copy)."""
        return self._velocity.copy()


@njit(cache=True)
def _motor_forces(desired_mps: np.ndarray, velocity_mps: np.ndarray, limit_mps: np.ndarray,
                  gain: np.ndarray, max_force_n: np.ndarray, rows: np.ndarray,
                  forces_n: np.ndarray) -> None:
    """Each robot's motor force into `forces_n[rows[k]]`: the desired velocity capped at
    the robot's top speed, the force towards it (`gain` per m/s of error), capped at its
    largest force."""
    for k in range(desired_mps.shape[0]):
        dx, dy = desired_mps[k, 0], desired_mps[k, 1]
        cap = min(1.0, limit_mps[k] / max(np.hypot(dx, dy), 1e-12))
        fx = (dx * cap - velocity_mps[k, 0]) * gain[k]
        fy = (dy * cap - velocity_mps[k, 1]) * gain[k]
        cap = min(1.0, max_force_n[k] / max(np.hypot(fx, fy), 1e-12))
        forces_n[rows[k], 0] = fx * cap
        forces_n[rows[k], 1] = fy * cap


@njit(cache=True)
def _over_limit(velocity_mps: np.ndarray, limit_mps: np.ndarray) -> np.ndarray:
    """(K,) int64 indices of the robots whose speed is above their limit."""
    over = np.empty(velocity_mps.shape[0], dtype=np.int64)
    n = 0
    for k in range(velocity_mps.shape[0]):
        if np.hypot(velocity_mps[k, 0], velocity_mps[k, 1]) > limit_mps[k]:
            over[n] = k
            n += 1
    return over[:n]
