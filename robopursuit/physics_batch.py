"""Stage 1 for many worlds — physics of B copies of one world, in a few pymunk spaces.

The batched core's physics (`robopursuit.batch`): desired velocities (B, N, 2) → true
positions and velocities (B, N, 2). The model is `physics.Physics`'s, with its kernels:
the same walls, bodies, motors, substeps and speed clamp.

Layout: the B worlds are tiled apart inside a few plain `pymunk.Space`s (worlds
``s::n_spaces`` in space s), each world's walls and robots shifted by its tile's offset,
far enough apart that no two worlds touch. Forces are written and states read through
`pymunk.batch` once per substep for a whole space. With more than one space, each space
is stepped in its own Python thread: pymunk's C calls release the GIL, and since one
space is only ever stepped by one thread, the result does not depend on the threads'
timing. Chipmunk's own threaded solver (``Space(threaded=True)``) is not used: it is
not deterministic.

Rounding: world 0 of each space sits at the origin, so with one world per space the
floats are those of `Physics`, bit for bit. A world at an offset carries its
coordinates as ``offset + x``, which rounds differently (to about 1e-15 m at the offsets
used here, growing slowly where contacts amplify it).

Per-world resets: `reset_worlds` rebuilds a space whose worlds all restart (what
`Physics.reset` does: Chipmunk keeps contact caches and bias velocities it does not
expose); a world restarting alone in a shared space gets new bodies and shapes (which
drops its contacts and bias velocities), the others go on untouched.

This module and `physics` are the only ones that import pymunk.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from pymunk import batch

# The kernels and settings of one world's physics: the batch shares its model.
from robopursuit.physics import (
    _ROBOT_CATEGORY,
    _STATE_FIELDS,
    _WALL_CATEGORY,
    _motor_forces,
    _over_limit,
    empty_space,
)
from robopursuit.world import World

#: Gap in metres between neighbouring tiles (beyond every wall's thickness).
TILE_GAP_M = 5.0


#: Most worlds one pymunk space holds by default. Chipmunk's cost per world grows with the
#: size of the space (measured on `classic`, one thread, CPU time: 35,000 world-steps/s in
#: one space of 256 worlds, 54,000 in four of 64; 23,000 in one of 1,024, 55,000-61,000 in
#: 16-64 spaces).
WORLDS_PER_SPACE = 64


def default_space_count(n_worlds: int) -> int:
    """How many spaces hold `n_worlds` worlds: at most `WORLDS_PER_SPACE` in each (one
    space up to 64 worlds, so a batch of one world is `Physics` bit for bit)."""
    return max(1, -(-n_worlds // WORLDS_PER_SPACE))


class _Space:
    """One pymunk space holding some of the batch's worlds."""

    def __init__(self, world: World, worlds: np.ndarray, offsets_m: np.ndarray) -> None:
        self.world = world
        self.worlds = worlds            # (K,) batch indices of the worlds it holds
        self.offsets_m = offsets_m      # (K, 2) each world's tile offset
        self.build()

    def build(self) -> None:
        """A new space: every world's walls, then every world's robots at their starts."""
        world = self.world
        space = empty_space(world)
        self.space = space
        n = world.n_robots
        self.bodies: list[list[pymunk.Body]] = [[] for _ in self.worlds]
        # The pymunk body id of each robot slot k·N + robot index.
        self._id_of_slot = np.zeros(len(self.worlds) * world.n_robots, dtype=np.int64)
        self.shapes: list[list[pymunk.Shape]] = [[] for _ in self.worlds]
        # Walls and robots of one world in `Physics._build`'s order, world by world.
        for k in range(len(self.worlds)):
            self._add_walls(k)
            self._add_robots(k)
        self._force_buffer = batch.Buffer()
        self._state_buffer = batch.Buffer()
        self.forces = np.zeros((len(space.bodies) + 1, 2))
        self.position = np.zeros((len(self.worlds), n, 2))
        self.velocity = np.zeros((len(self.worlds), n, 2))
        self._map_rows()
        self.read()

    def _add_walls(self, k: int) -> None:
        arena, physics = self.world.arena, self.world.physics
        static = self.space.static_body
        ox, oy = self.offsets_m[k].tolist()
        w, h, t = arena.width_m, arena.height_m, max(arena.wall_thickness_m, 0.2)
        shapes: list[pymunk.Shape] = []

        def box(x0: float, y0: float, x1: float, y1: float) -> pymunk.Poly:
            return pymunk.Poly.create_box_bb(static, pymunk.BB(x0 + ox, y0 + oy,
                                                               x1 + ox, y1 + oy))

        for x0, y0, x1, y1 in ((-t, -t, w + t, 0.0), (-t, h, w + t, h + t),
                               (-t, 0.0, 0.0, h), (w, 0.0, w + t, h)):
            shapes.append(box(x0, y0, x1, y1))
        for x0, y0, x1, y1 in arena.wall_boxes_m:
            shapes.append(box(x0, y0, x1, y1))
        for x0, y0, x1, y1 in arena.wall_segments_m:
            shapes.append(pymunk.Segment(static, (x0 + ox, y0 + oy), (x1 + ox, y1 + oy),
                                         arena.wall_thickness_m / 2))
        for poly in arena.obstacles_m:
            shapes.append(pymunk.Poly(static, [(p[0] + ox, p[1] + oy) for p in poly]))
        wall_filter = pymunk.ShapeFilter(categories=_WALL_CATEGORY)
        for s in shapes:
            s.filter = wall_filter
            s.elasticity = physics.wall_elasticity
            s.friction = physics.wall_friction
        self.space.add(*shapes)

    def _add_robots(self, k: int) -> None:
        world = self.world
        ox, oy = self.offsets_m[k].tolist()
        robot_filter = pymunk.ShapeFilter(group=1, categories=_ROBOT_CATEGORY)
        bodies, shapes = [], []
        for robot in world.robots:
            body = pymunk.Body(robot.mass_kg, pymunk.moment_for_circle(
                robot.mass_kg, 0.0, robot.radius_m))
            body.position = (robot.start_m[0] + ox, robot.start_m[1] + oy)
            shape = pymunk.Circle(body, robot.radius_m)
            shape.filter = robot_filter
            shape.elasticity = world.physics.wall_elasticity
            shape.friction = world.physics.wall_friction
            self.space.add(body, shape)
            bodies.append(body)
            shapes.append(shape)
        self.bodies[k], self.shapes[k] = bodies, shapes
        n = world.n_robots
        # pymunk's `Body.id` is a Python property: read once per body, kept by slot.
        self._id_of_slot[k * n:(k + 1) * n] = [b.id for b in bodies]
        for index, robot in enumerate(world.robots):
            self.place(k, index, np.asarray(robot.start_m))

    def _map_rows(self) -> None:
        """Rows of the batch calls (the space's own body order) of every robot."""
        ids = batch.Buffer()
        batch.get_space_bodies(self.space, batch.BodyFields.BODY_ID, ids)
        order = np.frombuffer(ids.int_buf(), dtype=np.int64)
        # Which row holds each robot's body id: a sorted look-up, in array operations
        # (the space holds thousands of bodies at large B).
        by_id = np.argsort(self._id_of_slot, kind="stable")
        sorted_ids = self._id_of_slot[by_id]
        where = np.minimum(np.searchsorted(sorted_ids, order), sorted_ids.size - 1)
        hit = sorted_ids[where] == order
        rows = np.empty(self._id_of_slot.size, dtype=np.int64)
        rows[by_id[where[hit]]] = np.flatnonzero(hit)
        self.rows = rows.reshape(len(self.worlds), -1)     # (K, N)
        self.flat_rows = rows
        # Rows in order (one world, or worlds added together and never restarted): read
        # them as a view rather than by fancy indexing, as `Physics` does.
        first = int(rows[0])
        in_order = bool(np.array_equal(rows, np.arange(first, first + rows.size)))
        self._read_rows: slice | np.ndarray = (slice(first, first + rows.size) if in_order
                                               else rows)
        self._at_origin = not self.offsets_m.any()
        if self.forces.shape[0] != len(order):
            self.forces = np.zeros((len(order), 2))

    def restart(self, ks: list[int]) -> None:
        """Worlds `ks` (of this space) back at their starts, at rest, with new bodies (the
        others untouched)."""
        for k in ks:
            self.space.remove(*self.bodies[k], *self.shapes[k])
            self._add_robots(k)
        self._map_rows()

    def place(self, k: int, index: int, position_m: np.ndarray) -> None:
        """Teleport robot `index` of world k to `position_m` (world coordinates), at rest."""
        body = self.bodies[k][index]
        ox, oy = self.offsets_m[k].tolist()
        body.position = (float(position_m[0]) + ox, float(position_m[1]) + oy)
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(body)

    def step(self, desired: np.ndarray, limit: np.ndarray, gain: np.ndarray,
             max_force: np.ndarray, substeps: int, sub_dt: float) -> None:
        """One control step of every world of the space ((K·N, 2) desired, (K·N,) rest)."""
        velocity = self.velocity.reshape(-1, 2)
        _motor_forces(desired, velocity, limit, gain, max_force, self.flat_rows,
                      self.forces)
        self._force_buffer.set_float_buf(self.forces.tobytes())
        for _ in range(substeps):
            batch.set_space_bodies(self.space, batch.BodyFields.FORCE, self._force_buffer)
            self.space.step(sub_dt)
        self.read()
        over = _over_limit(self.velocity.reshape(-1, 2), limit)
        if over.size:
            n = self.world.n_robots
            for flat in over.tolist():
                k, index = divmod(flat, n)
                body = self.bodies[k][index]
                body.velocity = body.velocity.scale_to_length(float(limit[flat]))
                self.velocity[k, index] = tuple(body.velocity)

    def read(self) -> None:
        self._state_buffer.clear()
        batch.get_space_bodies(self.space, _STATE_FIELDS, self._state_buffer)
        state = np.frombuffer(self._state_buffer.float_buf(), dtype=np.float64).reshape(-1, 4)
        mine = state[self._read_rows].reshape(self.position.shape[0], -1, 4)  # (K, N, 4)
        if self._at_origin:
            self.position[:] = mine[..., :2]
        else:
            self.position[:] = mine[..., :2] - self.offsets_m[:, None, :]
        self.velocity[:] = mine[..., 2:]


class BatchPhysics:
    """The pymunk spaces of B copies of one world.

    Args:
        world: the validated world.
        n_worlds: B.
        n_spaces: how many spaces share the worlds (default: `default_space_count`);
            world b lives in space ``b % n_spaces``. `step` steps them one after the other
            (the batched core steps groups of them in threads of its own: `step_space`).

    Attributes:
        positions_m, velocities_mps: (B, N, 2) true state (in each world's own frame),
            updated by `step`.
    """

    def __init__(self, world: World, n_worlds: int, n_spaces: int | None = None) -> None:
        self.world = world
        self.n_worlds = n_worlds
        self.n_spaces = min(n_worlds, n_spaces or default_space_count(n_worlds))
        self.dt_s = world.physics.control_dt_s
        self.substeps = world.substeps
        self._sub_dt = self.dt_s / self.substeps
        tau = world.physics.motor_time_constant_s
        n = world.n_robots
        gain = np.array([r.mass_kg / tau for r in world.robots])
        max_force = np.array([r.max_force_n for r in world.robots])
        arena = world.arena
        pitch_x = arena.width_m + 2 * max(arena.wall_thickness_m, 0.2) + TILE_GAP_M
        pitch_y = arena.height_m + 2 * max(arena.wall_thickness_m, 0.2) + TILE_GAP_M
        self.spaces: list[_Space] = []
        self._gain: list[np.ndarray] = []
        self._max_force: list[np.ndarray] = []
        for s in range(self.n_spaces):
            worlds = np.arange(s, n_worlds, self.n_spaces)
            k = np.arange(len(worlds))
            side = math.ceil(math.sqrt(len(worlds)))
            offsets = np.stack([(k % side) * pitch_x, (k // side) * pitch_y], axis=1)
            self.spaces.append(_Space(world, worlds, offsets.astype(np.float64)))
            self._gain.append(np.tile(gain, len(worlds)))
            self._max_force.append(np.tile(max_force, len(worlds)))
        self.positions_m = np.zeros((n_worlds, n, 2))
        self.velocities_mps = np.zeros((n_worlds, n, 2))
        self._gather()

    def _gather(self) -> None:
        if self.n_spaces == 1:
            sp = self.spaces[0]
            self.positions_m[:] = sp.position
            self.velocities_mps[:] = sp.velocity
            return
        for sp in self.spaces:
            self.positions_m[sp.worlds] = sp.position
            self.velocities_mps[sp.worlds] = sp.velocity

    def reset_worlds(self, worlds: np.ndarray) -> None:
        """Worlds `worlds` (batch indices) back at their starts, at rest (see the module
        docstring); the others keep their state."""
        chosen = np.zeros(self.n_worlds, dtype=bool)
        chosen[worlds] = True
        for sp in self.spaces:
            mine = chosen[sp.worlds]
            if not mine.any():
                continue  # untouched (another thread may be stepping it)
            if mine.all():
                sp.build()
            else:
                sp.restart(np.flatnonzero(mine).tolist())
                sp.read()
            self.positions_m[sp.worlds] = sp.position
            self.velocities_mps[sp.worlds] = sp.velocity

    def place(self, world: int, index: int, position_m: np.ndarray) -> None:
        """Teleport robot `index` of world `world` and stop it (a respawn)."""
        sp = self.spaces[world % self.n_spaces]
        k = world // self.n_spaces
        sp.place(k, index, position_m)
        sp.read()
        self.positions_m[world] = sp.position[k]
        self.velocities_mps[world] = sp.velocity[k]

    def step(self, desired_velocity_mps: np.ndarray, max_speed_mps: np.ndarray) -> None:
        """One control step of every world.

        Args:
            desired_velocity_mps: (B, N, 2) what each robot asks for.
            max_speed_mps: (B, N) each robot's top speed now.
        """
        desired = desired_velocity_mps
        if type(desired) is not np.ndarray or desired.dtype != np.float64 \
                or not desired.flags.c_contiguous:
            desired = np.ascontiguousarray(desired, dtype=np.float64)
        limit = max_speed_mps
        if type(limit) is not np.ndarray or limit.dtype != np.float64 \
                or not limit.flags.c_contiguous:
            limit = np.ascontiguousarray(limit, dtype=np.float64)
        for s, sp in enumerate(self.spaces):
            if self.n_spaces == 1:
                d, lim = desired.reshape(-1, 2), limit.reshape(-1)
            else:
                d = np.ascontiguousarray(desired[sp.worlds]).reshape(-1, 2)
                lim = np.ascontiguousarray(limit[sp.worlds]).reshape(-1)
            sp.step(d, lim, self._gain[s], self._max_force[s], self.substeps, self._sub_dt)
        self._gather()

    def step_space(self, space: int, desired_velocity_mps: np.ndarray,
                   max_speed_mps: np.ndarray) -> None:
        """One control step of the worlds of pymunk space `space` only (what a thread of
        the batched core runs; the arrays are the whole batch's (B, N, 2) and (B, N))."""
        sp = self.spaces[space]
        d = np.ascontiguousarray(desired_velocity_mps[sp.worlds], dtype=np.float64)
        lim = np.ascontiguousarray(max_speed_mps[sp.worlds], dtype=np.float64)
        sp.step(d.reshape(-1, 2), lim.reshape(-1), self._gain[space], self._max_force[space],
                self.substeps, self._sub_dt)
        self.positions_m[sp.worlds] = sp.position
        self.velocities_mps[sp.worlds] = sp.velocity

    def close(self) -> None:
        """Release the spaces (idempotent; the batch is not usable afterwards)."""
        self.spaces = []


__all__ = ["TILE_GAP_M", "WORLDS_PER_SPACE", "BatchPhysics", "default_space_count"]
