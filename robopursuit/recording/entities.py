"""What a recording holds: each `StepRecord` → rows of buffered columns → entity paths.

`EntityLog` is the recording's content: the static scene (arena, colours, styles), one
buffered row per step (`log_step`), and the columns sent for a batch of rows (`send`). The
stream's lifecycle (opening, flushing on time or count, closing, checking the file) is
`robopursuit.recording.stream`; the `Recorder` there owns one `EntityLog`.

Cost: the recorder buffers each step's arrays (a few copies, no Rerun call) and sends
them every `flush_every` steps (whatever the episodes; and on close) as *columns*
(``send_columns``: one call per entity for the whole batch, covariance ellipses and rays
computed for the whole batch in a few array operations). Each call has a fixed cost in
Rerun, so big batches are what keeps recording cheap; a live viewer additionally gets a
batch every `flush_interval_s`. A run without a recorder does not touch this module.

What a recording holds (entity paths; ``<name>`` is a robot name such as ``pursuer_0``):

====================================  ==========================================================
``world``                             static transform that shows y (north) up in 2D views
``world/arena/solid``                 static image of walls and obstacles, filled
``world/arena/walls``                 static wall edges (line strips)
``world/pellets``                     pellets still on the board (re-logged when one is eaten)
``world/power_pellets``               power pellets still on the board
``world/robots/<name>``               true position (disk of the robot's radius; blue = scared)
``world/robots/<name>/trail``         one segment per step; the blueprint shows the last
                                      `trail_s` seconds
``world/robots/<name>/behavior``      ring around the robot: colour and label = chosen behavior
``world/beliefs/<obs>/<tgt>``         what robot obs believes of robot tgt: mean (point) and
                                      2σ covariance ellipse (closed line strip), and the
                                      covariance as numbers: ``sigma_x_m``, ``sigma_y_m``
                                      (standard deviations, m) and ``rho`` (correlation)
``world/beliefs/<obs>/<tgt>/grid``    the grid filter's belief as a heat map (grid estimator)
``world/beliefs/<obs>/<tgt>/particles``
                                      the particle filter's particles with weight (particle
                                      estimator): points in the target's colour, opacity by
                                      weight (`rendering.particle_alpha`), and the weights
                                      as ``weight``
``world/rays/<obs>/seen``             observer → measured position of every target it saw
``world/rays/<obs>/missed``           observer → true position of every target it missed;
                                      class id = `sensors.Status` code, named and coloured
                                      by the annotation context on ``world/rays`` (occluded,
                                      out of range, dropout)
``metrics/score``                     the game score
``metrics/reward/<name>``             each robot's reward
``metrics/q/<name>/<behavior>``       Q-value of each behavior (learning robots), logged at
                                      the steps where a decision is made
``metrics/td_error/<name>``           TD error (learning robots; at decisions)
``metrics/epsilon/<name>``            exploration rate (learning robots; at decisions)
``log/events``                        episode start/end, pellets, power pellets, scared pursuers
                                      eaten, capture
====================================  ==========================================================

Timelines: ``step`` counts control steps over the whole file (episode after episode, so
episodes never overlap), ``sim_time`` is the simulated time on the same scale, and
``episode`` is the episode's number: its index in the file (0, 1, ...), or the number
the caller gives (``train``/``evaluate`` use the run's episode numbers, so a recording of
every Nth training episode shows 0, N, 2N, ...). ``log/events`` marks where each episode
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.encodings import Vec2DBatch

from robopursuit.rendering import (
    MISS_RGB,
    PARTICLE_RADIUS_M,
    PELLET_RGB,
    POWER_PELLET_RADIUS_FACTOR,
    POWER_PELLET_RGB,
    SCARED_RGB,
    WALL_EDGE_RGB,
    WALL_FILL_RGB,
    behavior_color,
    ellipse_points,
    particle_alpha,
    robot_colors,
    solid_mask,
)
from robopursuit.rendering import PELLET_RADIUS_FACTOR as _PELLET_R
from robopursuit.sensors import Status

if TYPE_CHECKING:
    from robopursuit.simulation import StepRecord
    from robopursuit.world import World

#: Status names shown on missed rays.
_MISS_NAMES = {int(Status.OUT_OF_RANGE): "out of range", int(Status.OCCLUDED): "occluded",
               int(Status.DROPOUT): "dropout"}
#: Segments of a covariance ellipse outline (smooth at arena scale, small in the file).
_ELLIPSE_SEGMENTS = 24
#: Largest side of the static wall image, in pixels.
_SOLID_MAX_PX = 512


def _strips(points_m: np.ndarray) -> pa.Array:
    """Equal-length line strips (S, K, 2) as the Arrow array ``LineStrips2D`` stores.

    Built directly with the offsets of equal-length strips: rerun's generic conversion
    walks the strips one by one in Python, which was most of a flush's cost.
    """
    s, k = points_m.shape[:2]
    inner = Vec2DBatch(np.ascontiguousarray(points_m, dtype=np.float32).reshape(-1, 2)
                       ).as_arrow_array()
    offsets = pa.array(np.arange(s + 1, dtype=np.int32) * k)
    return pa.ListArray.from_arrays(offsets, inner,
                                    type=pa.list_(pa.field("item", inner.type, nullable=False)))


def _rgba(rgb: tuple[int, int, int] | np.ndarray, alpha: int = 255) -> np.ndarray:
    return np.append(np.asarray(rgb, dtype=np.uint8), np.uint8(alpha))


@functools.lru_cache(maxsize=256)
def _behavior_rgba(name: str) -> np.ndarray:
    """The RGBA of a behavior's ring (cached: a flush asks once per logged step)."""
    return _rgba(behavior_color(name))


class _Buffer:
    """Steps logged since the last flush, row by row into preallocated arrays.

    Writing a row is a handful of array assignments and no Rerun call; a flush hands
    whole columns (``[:rows]`` views) to Rerun. The arrays double when full. A new buffer
    is made for every batch, so nothing Rerun may still reference is overwritten.

    Args:
        n: robots.
        pairs: (observer, target) pairs whose beliefs are kept.
        capacity: rows allocated at first.
    """

    def __init__(self, n: int, pairs: int, capacity: int) -> None:
        self.rows = 0
        c = max(1, capacity)
        self.step = np.zeros(c, np.int64)
        self.sim_time_s = np.zeros(c)
        self.episode = np.zeros(c, np.int64)
        self.positions = np.zeros((c, n, 2))
        self.previous = np.zeros((c, n, 2))
        self.scared = np.zeros((c, n), bool)
        self.mean = np.zeros((c, pairs, 2), np.float32)  # float32: what the file stores
        self.cov = np.zeros((c, pairs, 2, 2), np.float32)
        self.range_m = np.zeros((c, n, n))
        self.bearing = np.zeros((c, n, n))
        self.status = np.zeros((c, n, n), np.int8)
        self.score = np.zeros(c)
        self.rewards = np.zeros((c, n))
        self.behaviors: list[tuple[str | None, ...]] = []
        self.cell_mass: list[tuple[int, np.ndarray, float]] = []
        #: (row, (K, 2) positions, (K,) weights, (pairs,) counts): the particles with
        #: weight of every pair of one step, pair after pair.
        self.particles: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        #: series path → (rows, values) for sparse scalar series (Q, TD error, epsilon).
        self.series: dict[str, tuple[list[int], list[float]]] = {}
        self.pellets: list[tuple[int, np.ndarray]] = []
        self.power: list[tuple[int, np.ndarray]] = []
        self.events: list[tuple[int, str, str]] = []

    _ARRAYS = ("step", "sim_time_s", "episode", "positions", "previous", "scared", "mean",
               "cov", "range_m", "bearing", "status", "score", "rewards")

    def next_row(self) -> int:
        """Index of the row to fill (grows the arrays when they are full).

        The row counts (`rows`, ``len``) only once `commit` is called, after everything
        of the step is written: a step interrupted half-way (Ctrl-C) is then left out
        whole by `trim` instead of leaving the lists out of step with the arrays.
        """
        row = self.rows
        if row == len(self.step):
            for name in self._ARRAYS:
                a = getattr(self, name)
                setattr(self, name, np.concatenate([a, np.zeros_like(a)]))
        return row

    def commit(self) -> None:
        """The row `next_row` gave is complete."""
        self.rows += 1

    def trim(self) -> None:
        """Drop whatever an interrupted step wrote for a row it did not commit."""
        t = self.rows
        del self.behaviors[t:]
        for changes in (self.cell_mass, self.particles, self.pellets, self.power,
                        self.events):
            while changes and changes[-1][0] >= t:
                changes.pop()
        for rows, values in self.series.values():
            n = min(len(rows), len(values))
            while n and rows[n - 1] >= t:
                n -= 1
            del rows[n:], values[n:]

    def __len__(self) -> int:
        return self.rows

    def view(self, name: str) -> np.ndarray:
        """The filled rows of one array."""
        return getattr(self, name)[:self.rows]


class EntityLog:
    """What a recording shows of a world: the static scene, one row per step, the columns.

    It keeps the timelines too (``step`` and ``sim_time`` run on over episodes, see the
    module docstring), since every row carries them. It sends nothing by itself:
    `log_static` once, `log_step` per record into the current buffer, and `take` then
    `send` when the stream's owner flushes.

    Args:
        world: the world every logged record comes from.
        stream: the recording stream logged to (static content and first-use styles go
            straight to it; rows go through `send`).
        capacity: rows a new buffer allocates at first (it doubles when full).
    """

    def __init__(self, world: World, stream: rr.RecordingStream, capacity: int) -> None:
        self.world = world
        self.stream = stream
        self.capacity = capacity
        self.names = tuple(r.name for r in world.robots)
        self.colors = robot_colors(world)
        self.radii_m = np.array([r.radius_m for r in world.robots])
        self.dt_s = world.physics.control_dt_s
        self.episodes = 0  #: episodes started so far
        self._episode = -1
        self._seed: int | None = None
        self._note: str | None = None
        #: Per robot, the decision mapping last logged (see `_log_decisions`).
        self._decisions_logged: list[object] = [None] * world.n_robots
        self._episode_steps = 0
        self._next_step = 0
        self._step_base = 0
        self._time_base_s = 0.0
        self._last_positions: np.ndarray | None = None
        self._series_styled: set[str] = set()
        n = world.n_robots
        self._obs_idx, self._tgt_idx = np.nonzero(~np.eye(n, dtype=bool))  # (observer, target)
        self._buffer = self._new_buffer()

    def _new_buffer(self) -> _Buffer:
        return _Buffer(self.world.n_robots, len(self._obs_idx), self.capacity)

    def buffered(self) -> int:
        """Steps buffered since the last `take`."""
        return len(self._buffer)

    def take(self) -> _Buffer | None:
        """The buffered rows (None if there are none); later rows go to a new buffer."""
        b = self._buffer
        if not len(b):
            return None
        self._buffer = self._new_buffer()
        return b

    # -- static content ---------------------------------------------------------------

    def log_static(self) -> None:
        """Log what never changes: the view transform, the walls, and every entity's style."""
        rec, world, arena = self.stream, self.world, self.world.arena
        # Rerun's 2D views draw y down; a half-turn about x shows the arena north-up while
        # every logged coordinate stays in world metres.
        rec.log("world", rr.Transform3D(
            translation=[0.0, arena.height_m, 0.0],
            rotation_axis_angle=rr.RotationAxisAngle(axis=[1.0, 0.0, 0.0], radians=np.pi)),
            static=True)
        # A pure maze is drawn exactly at one pixel per cell; anything else finely enough.
        maze_only = (arena.wall_boxes_m.shape[0] and not arena.obstacles_m
                     and not arena.wall_segments_m.shape[0])
        pixel_m = arena.cell_m if maze_only else max(arena.width_m, arena.height_m) / _SOLID_MAX_PX
        solid = solid_mask(world, pixel_m)
        image = np.zeros((*solid.shape, 4), dtype=np.uint8)
        image[solid] = _rgba(WALL_FILL_RGB)
        rec.log("world/arena/solid", rr.Transform3D(scale=[pixel_m, pixel_m, 1.0]), static=True)
        rec.log("world/arena/solid", rr.Image(image, opacity=1.0, draw_order=-10.0),
                static=True)
        edges = arena.sight_edges_m.reshape(-1, 2, 2)
        rec.log("world/rays", rr.AnnotationContext([
            rr.AnnotationInfo(id=code, label=label, color=_rgba(MISS_RGB[code], 200))
            for code, label in _MISS_NAMES.items()]), static=True)
        rec.log("world/arena/walls", rr.LineStrips2D(edges, radii=0.04, colors=WALL_EDGE_RGB,
                                                     draw_order=-5.0), static=True)
        evader_r = world.robots[world.evader_index].radius_m
        rec.log("world/pellets", rr.Points2D.from_fields(
            radii=_PELLET_R * evader_r, colors=PELLET_RGB, draw_order=0.0), static=True)
        rec.log("world/power_pellets", rr.Points2D.from_fields(
            radii=POWER_PELLET_RADIUS_FACTOR * evader_r, colors=POWER_PELLET_RGB,
            draw_order=0.0), static=True)
        for i, name in enumerate(self.names):
            rec.log(f"world/robots/{name}", rr.Points2D.from_fields(
                radii=self.radii_m[i], labels=name, show_labels=True, draw_order=20.0),
                static=True)
            rec.log(f"world/robots/{name}/trail", rr.LineStrips2D.from_fields(
                radii=0.05, colors=self.colors[i], draw_order=5.0), static=True)
            # No static half-size: a static shape alone would draw a ring at the origin.
            rec.log(f"world/robots/{name}/behavior", rr.Ellipses2D.from_fields(
                line_radii=0.06, show_labels=True, draw_order=19.0), static=True)
            rec.log(f"metrics/reward/{name}", rr.SeriesLines(
                colors=self.colors[i], names=f"reward {name}", widths=1.5), static=True)
            rec.log(f"world/rays/{name}/seen", rr.LineStrips2D.from_fields(
                radii=0.03, draw_order=8.0), static=True)
            rec.log(f"world/rays/{name}/missed", rr.LineStrips2D.from_fields(
                radii=0.02, show_labels=False, draw_order=7.0), static=True)
            for j, target in enumerate(self.names):
                if i == j:
                    continue
                rec.log(f"world/beliefs/{name}/{target}",
                        rr.Points2D.from_fields(radii=0.12, colors=self.colors[j],
                                                draw_order=15.0),
                        rr.LineStrips2D.from_fields(radii=0.05, colors=self.colors[j],
                                                    draw_order=14.0), static=True)
        rec.log("metrics/score", rr.SeriesLines(colors=[240, 240, 240], names="score",
                                                widths=2.0), static=True)

    # -- logging ----------------------------------------------------------------------

    def start_episode(self, seed: int | None = None, index: int | None = None,
                      note: str | None = None) -> None:
        """Mark the start of a new episode; the next record logged is its step 0.

        Args:
            seed: the episode's seed (shown in the event log).
            index: the episode's number on the ``episode`` timeline and in the event log
                (default: the previous number + 1, from 0). ``train --record-every N``
                passes the training episode, so a recording of episodes 0, N, 2N, ...
                is numbered like ``metrics.csv``. Numbers should increase through a file.
            note: appended to the "episode starts" event (e.g. "training, ε = 0.05").
        """
        if self._episode >= 0 and self._episode_steps == 0:
            # Started twice without a step: keep one episode, with the latest details.
            self._seed, self._note = seed, note
            if index is not None:
                self._episode = int(index)
            return
        self._episode = self._episode + 1 if index is None else int(index)
        self.episodes += 1
        self._seed, self._note = seed, note
        self._decisions_logged = [None] * self.world.n_robots
        self._episode_steps = 0
        self._step_base = self._next_step
        self._time_base_s = self._next_step * self.dt_s
        self._last_positions = None

    def log_step(self, record: StepRecord) -> None:
        """Buffer one step's record as a row (sent by `send`).

        A record with ``step == 0`` that does not directly follow `start_episode` starts a
        new episode by itself, so a caller that only logs records still gets episodes.
        """
        if self._episode < 0 or (record.step == 0 and self._episode_steps > 0):
            self.start_episode(None)
        b = self._buffer
        row = b.next_row()
        step = self._step_base + record.step
        self._next_step = step + 1
        self._episode_steps += 1
        b.step[row] = step
        b.sim_time_s[row] = self._time_base_s + record.time_s
        b.episode[row] = self._episode
        b.positions[row] = record.positions_m
        b.previous[row] = (record.positions_m if self._last_positions is None
                           else self._last_positions)
        if record.game is not None and record.game.events.pursuers_eaten:
            # An eaten pursuer respawns at its start: no trail segment across the arena.
            eaten = list(record.game.events.pursuers_eaten)
            b.previous[row, eaten] = record.positions_m[eaten]
        self._last_positions = b.positions[row]
        b.scared[row] = record.scared_s > 0
        beliefs = record.beliefs
        b.mean[row] = beliefs.mean_m[self._obs_idx, self._tgt_idx]
        b.cov[row] = beliefs.cov_m2[self._obs_idx, self._tgt_idx]
        if beliefs.cell_mass is not None:
            b.cell_mass.append((row, np.array(beliefs.cell_mass, dtype=float), beliefs.cell_m))
        if beliefs.particles_m is not None and beliefs.particle_weights is not None:
            w = beliefs.particle_weights[self._obs_idx, self._tgt_idx]  # (pairs, P)
            kept = w > 0.0  # a belief's slots without weight are padding
            b.particles.append((
                row, beliefs.particles_m[self._obs_idx, self._tgt_idx][kept].astype(np.float32),
                w[kept].astype(np.float32), kept.sum(axis=1)))
        m = record.measurements
        b.range_m[row] = m.range_m
        b.bearing[row] = m.bearing_rad
        b.status[row] = m.status
        game = record.game
        b.score[row] = 0.0 if game is None else game.score
        b.rewards[row] = record.rewards
        self._log_decisions(row, record)
        self._log_board(row, record)
        self._log_events(row, record)
        b.commit()

    def _log_decisions(self, row: int, record: StepRecord) -> None:
        b = self._buffer
        behaviors: list[str | None] = []
        logged = self._decisions_logged
        for i, decision in enumerate(record.decisions):
            behavior = decision.behavior if decision is not None else None
            behaviors.append(None if behavior is None else str(behavior))
            # A learner holds a decision (the same `Decision`) for several steps: its
            # Q-values and TD error are logged once, at the step it was made (a held
            # behavior is not re-evaluated, and logging it again would only repeat them).
            if decision is None or decision is logged[i]:
                continue
            logged[i] = decision
            name = self.names[i]
            for bname, value in (decision.q or {}).items():
                self._series(f"metrics/q/{name}/{bname}", row, value, str(bname),
                             f"Q {name} {bname}")
            self._series(f"metrics/td_error/{name}", row, decision.td_error,
                         None, f"TD error {name}")
            self._series(f"metrics/epsilon/{name}", row, decision.epsilon,
                         None, f"epsilon {name}")
        b.behaviors.append(tuple(behaviors))

    def _series(self, path: str, row: int, value: object, behavior: str | None,
                label: str) -> None:
        """Buffer one value of a sparse series (styled on first use: colour of `behavior`)."""
        if value is None:
            return
        try:
            v = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return
        if path not in self._series_styled:
            self._series_styled.add(path)
            rgb = behavior_color(behavior) if behavior is not None else None
            self.stream.log(path, rr.SeriesLines(names=label, widths=1.5, colors=rgb),
                            static=True)
        rows, values = self._buffer.series.setdefault(path, ([], []))
        rows.append(row)
        values.append(v)

    def _log_board(self, row: int, record: StepRecord) -> None:
        # The board only changes when the game says something was eaten (or a new episode
        # starts), so the per-step check is O(1).
        arena, b = self.world.arena, self._buffer
        events = record.game.events if record.game is not None else None
        if self._episode_steps == 1 or (events is not None and events.pellets_eaten):
            b.pellets.append((row, arena.pellets_m[np.asarray(record.pellets_left, bool)]))
        if self._episode_steps == 1 or (events is not None and events.power_pellets_eaten):
            b.power.append((row, arena.power_pellets_m[np.asarray(record.power_left, bool)]))

    def _log_events(self, row: int, record: StepRecord) -> None:
        ev = self._buffer.events
        if self._episode_steps == 1:
            details = [f"seed {self._seed}"] if self._seed is not None else []
            details += [self._note] if self._note else []
            more = f" ({'; '.join(details)})" if details else ""
            ev.append((row, f"episode {self._episode} starts{more}", "INFO"))
        game = record.game
        if game is None:
            return
        e = game.events
        left = int(np.count_nonzero(record.pellets_left))
        for _ in e.pellets_eaten:
            ev.append((row, f"pellet eaten ({left} left)", "DEBUG"))
        if e.power_pellets_eaten:
            ev.append((row, "power pellet eaten: pursuers are scared", "INFO"))
        for p in e.pursuers_eaten:
            ev.append((row, f"scared {self.names[p]} eaten by the evader", "INFO"))
        if e.captured_by is not None:
            ev.append((row, f"evader captured by {self.names[e.captured_by]}", "WARN"))
        if game.outcome is not None:
            ev.append((row, f"episode {self._episode} ends: {game.outcome}, score "
                            f"{game.score:.1f} after {record.step} steps "
                            f"({record.time_s:.1f} s)", "INFO"))

    # -- sending ----------------------------------------------------------------------

    def send(self, b: _Buffer) -> None:
        """Send a buffer's rows (from `take`) to the stream, one column send per entity."""
        b.trim()
        rec = self.stream
        steps = b.view("step")
        # Whole nanoseconds: float seconds such as 0.1 * 41 would otherwise carry noise.
        times = np.round(b.view("sim_time_s") * 1e9).astype(np.int64).astype("timedelta64[ns]")
        episodes = b.view("episode")

        def index(rows: np.ndarray | slice = slice(None)) -> list[rr.TimeColumn]:
            return [rr.TimeColumn("step", sequence=steps[rows]),
                    rr.TimeColumn("sim_time", duration=times[rows]),
                    rr.TimeColumn("episode", sequence=episodes[rows])]

        everything = index()
        positions = b.view("positions")  # (T, N, 2)
        previous = b.view("previous")
        scared = b.view("scared")  # (T, N)
        t = len(b)
        for i, name in enumerate(self.names):
            colors = np.where(scared[:, i, None], _rgba(SCARED_RGB), _rgba(self.colors[i]))
            rec.send_columns(f"world/robots/{name}", everything,
                             rr.Points2D.columns(positions=positions[:, i], colors=colors))
            segments = np.stack([previous[:, i], positions[:, i]], axis=1)  # (T, 2, 2)
            rec.send_columns(f"world/robots/{name}/trail", everything,
                             rr.LineStrips2D.columns(strips=_strips(segments)))
            chosen = [k for k in range(t) if b.behaviors[k][i] is not None]
            if chosen:
                labels = [b.behaviors[k][i] for k in chosen]
                rec.send_columns(
                    f"world/robots/{name}/behavior", index(np.asarray(chosen)),
                    rr.Ellipses2D.columns(
                        centers=positions[chosen, i], labels=labels,
                        half_sizes=np.full((len(chosen), 2), 1.6 * self.radii_m[i]),
                        colors=np.array([_behavior_rgba(s) for s in labels])))  # type: ignore[arg-type]
            rec.send_columns(f"metrics/reward/{name}", everything,
                             rr.Scalars.columns(scalars=b.view("rewards")[:, i]))
        rec.send_columns("metrics/score", everything,
                         rr.Scalars.columns(scalars=b.view("score")))
        self._send_beliefs(b, index)
        self._send_rays(b, positions, everything)
        for path, (rows, values) in b.series.items():
            if not rows:  # only an interrupted step's value, trimmed
                continue
            rec.send_columns(path, index(np.asarray(rows)),
                             rr.Scalars.columns(scalars=np.asarray(values)))
        for path, changes in (("world/pellets", b.pellets), ("world/power_pellets", b.power)):
            if changes:
                rows = np.array([r for r, _ in changes])
                pts = np.concatenate([p for _, p in changes]).reshape(-1, 2)
                rec.send_columns(path, index(rows), rr.Points2D.columns(positions=pts).partition(
                    [len(p) for _, p in changes]))
        if b.events:
            rows = np.array([r for r, _, _ in b.events])
            rec.send_columns("log/events", index(rows), rr.TextLog.columns(
                text=[s for _, s, _ in b.events], level=[lv for _, _, lv in b.events]))

    def _send_beliefs(self, b: _Buffer, index: object) -> None:
        rec = self.stream
        obs_idx, tgt_idx = self._obs_idx, self._tgt_idx
        mean, cov = b.view("mean"), b.view("cov")  # (T, P, 2), (T, P, 2, 2)
        outlines = ellipse_points(mean, cov, n=_ELLIPSE_SEGMENTS)  # (T, P, K, 2)
        everything = index()  # type: ignore[operator]
        sigma = np.sqrt(np.maximum(np.stack([cov[..., 0, 0], cov[..., 1, 1]], axis=-1), 0.0))
        denom = sigma[..., 0] * sigma[..., 1]
        rho = np.divide(cov[..., 0, 1], denom, out=np.zeros_like(denom), where=denom > 0)
        for k, (i, j) in enumerate(zip(obs_idx, tgt_idx, strict=True)):
            columns = [*rr.Points2D.columns(positions=mean[:, k]),
                       *rr.LineStrips2D.columns(strips=_strips(outlines[:, k])),
                       *rr.AnyValues.columns(sigma_x_m=sigma[:, k, 0], sigma_y_m=sigma[:, k, 1],
                                             rho=rho[:, k])]
            rec.send_columns(f"world/beliefs/{self.names[i]}/{self.names[j]}", everything,
                             columns)
        if b.particles:
            self._send_particles(b, index)
        if not b.cell_mass:
            return
        rows = np.array([r for r, _, _ in b.cell_mass])
        mass = np.stack([m for _, m, _ in b.cell_mass])  # (R, N, N, ny, nx)
        cell_m = b.cell_mass[0][2]
        ny, nx = mass.shape[-2:]
        peak = mass.max(axis=(-2, -1), keepdims=True)
        alpha = (np.sqrt(mass / np.where(peak > 0, peak, 1.0)) * 200).astype(np.uint8)
        fmt = rr.components.ImageFormat(width=nx, height=ny, color_model="RGBA",
                                        channel_datatype="U8")
        for i, obs in enumerate(self.names):
            for j, tgt in enumerate(self.names):
                if i == j:
                    continue
                path = f"world/beliefs/{obs}/{tgt}/grid"
                if path not in self._series_styled:
                    self._series_styled.add(path)
                    rec.log(path, rr.Transform3D(scale=[cell_m, cell_m, 1.0]), static=True)
                    rec.log(path, rr.Image.from_fields(format=fmt, draw_order=-1.0),
                            static=True)
                # Image row 0 is grid row iy = 0 (south); the parent transform puts it there.
                img = np.empty((len(rows), ny, nx, 4), dtype=np.uint8)
                img[..., :3] = self.colors[j]
                img[..., 3] = alpha[:, i, j]
                rec.send_columns(path, index(rows),  # type: ignore[operator]
                                 rr.Image.columns(buffer=img.reshape(len(rows), -1)))

    def _send_particles(self, b: _Buffer, index: object) -> None:
        """Each pair's particles over the buffered steps: one column send per pair."""
        rec = self.stream
        rows = np.array([r for r, _, _, _ in b.particles])
        counts = np.stack([c for _, _, _, c in b.particles])  # (R, pairs)
        flat = counts.ravel()
        # The points come step by step, pair by pair within a step; each pair's column
        # wants them pair by pair, step by step. Where each (step, pair) block goes:
        pair_total = counts.sum(axis=0)
        pair_start = np.cumsum(pair_total) - pair_total
        block_to = pair_start[None, :] + np.cumsum(counts, axis=0) - counts
        block_from = np.cumsum(flat) - flat
        to = np.repeat(block_to.ravel() - block_from, flat) + np.arange(flat.sum())
        points = np.empty((len(to), 2), dtype=np.float32)
        points[to] = np.concatenate([p for _, p, _, _ in b.particles])
        as_logged = np.concatenate([w for _, _, w, _ in b.particles])
        weights = np.empty(len(to), dtype=np.float32)
        weights[to] = as_logged
        alpha = np.empty(len(to), dtype=np.uint32)
        alpha[to] = particle_alpha(as_logged, np.repeat(flat, flat))
        ends = np.cumsum(pair_total)
        for k, (i, j) in enumerate(zip(self._obs_idx, self._tgt_idx, strict=True)):
            path = f"world/beliefs/{self.names[i]}/{self.names[j]}/particles"
            if path not in self._series_styled:
                self._series_styled.add(path)
                rec.log(path, rr.Points2D.from_fields(radii=PARTICLE_RADIUS_M, draw_order=13.0),
                        static=True)
            part = slice(ends[k] - pair_total[k], ends[k])
            r, g, bl = (int(v) for v in self.colors[j])
            colors = alpha[part] | np.uint32((r << 24) | (g << 16) | (bl << 8))  # 0xRRGGBBAA
            offsets = np.concatenate([[0], np.cumsum(counts[:, k])]).astype(np.int32)
            rec.send_columns(path, index(rows), [  # type: ignore[operator]
                *rr.Points2D.columns(positions=points[part], colors=colors).partition(
                    counts[:, k]),
                # One list of weights per step, built as Arrow: a flat array would go
                # through rerun's per-value Python path (≈ 1 ms a step).
                *rr.AnyValues.columns(weight=pa.ListArray.from_arrays(
                    offsets, pa.array(weights[part])))])

    def _send_rays(self, b: _Buffer, positions: np.ndarray, everything: list) -> None:
        rec = self.stream
        rng = b.view("range_m")  # (T, N, N)
        brg = b.view("bearing")
        status = b.view("status")
        seen = status == Status.SEEN
        missed = (status != Status.SEEN) & (status != Status.SELF)
        rays_end = positions[:, :, None, :] + np.stack(
            [np.nan_to_num(rng) * np.cos(np.nan_to_num(brg)),
             np.nan_to_num(rng) * np.sin(np.nan_to_num(brg))], axis=-1)  # (T, N, N, 2)
        target_rgba = np.concatenate([self.colors, np.full((len(self.names), 1), 160,
                                                           np.uint8)], axis=1)
        for i, obs in enumerate(self.names):
            t_idx, j_idx = np.nonzero(seen[:, i])
            strips = np.stack([positions[t_idx, i], rays_end[t_idx, i, j_idx]], axis=1)
            rec.send_columns(f"world/rays/{obs}/seen", everything, rr.LineStrips2D.columns(
                strips=_strips(strips), colors=target_rgba[j_idx],
            ).partition(seen[:, i].sum(axis=1)))
            t_idx, j_idx = np.nonzero(missed[:, i])
            strips = np.stack([positions[t_idx, i], positions[t_idx, j_idx]], axis=1)
            # Why it was missed is a class id: names and colours come from the annotation
            # context, which is far cheaper than a label string per ray.
            rec.send_columns(f"world/rays/{obs}/missed", everything, rr.LineStrips2D.columns(
                strips=_strips(strips), class_ids=status[t_idx, i, j_idx].astype(np.uint16),
            ).partition(missed[:, i].sum(axis=1)))


__all__ = ["EntityLog"]
