"""The control loop: wires stages 1–7 into `Simulation.step()`; it holds no maths of its own.

One control step, in order (docs/design.md, One control step):

1. every robot decides a command from its current observation (behavior/action selection,
   or a command given by the caller, e.g. a gymnasium agent);
2. physics carries out the commands;
3. the game scores the new positions (and respawns eaten scared pursuers);
4. sensors measure; 5. estimators predict and update the beliefs;
6. learners get their reward and the observation it led to.

Every step's `Beliefs` carries `Beliefs.age_s`, kept here rather than in the estimators so
that it means the same whatever the estimator: seconds since observer i last measured
target j (``inf`` until a first measurement, and again from a respawn on, until it is
measured where it reappeared).

Randomness: one `numpy.random.SeedSequence(seed)` per episode, spawned into independent
streams for the sensors, the estimator and each robot's controller, so the same world and
seed give the same episode bit for bit.
"""

from __future__ import annotations

import functools
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robopursuit import interrupts
from robopursuit.assembly import ControllerSpec, build_controllers
from robopursuit.contract import (
    BeliefRow,
    Command,
    ControllerProtocol,
    Decision,
    Observation,
    Shared,
)
from robopursuit.contract import CommandError as CommandError
from robopursuit.contract import check_command as check_command
from robopursuit.estimation import Beliefs, Estimator, make_estimator, truth_beliefs
from robopursuit.estimation.params import EstimationParams
from robopursuit.game import Game, GameStep, Outcome
from robopursuit.navigation import navigation_grid
from robopursuit.physics import Physics
from robopursuit.sensors import Board, Measurements, OwnState, Sensor
from robopursuit.world import World, WorldError, load_world

# Order of the per-episode random streams spawned from the episode's seed.
_SENSOR_STREAM, _ESTIMATOR_STREAM, _CONTROLLER_STREAMS = 0, 1, 2

# `CommandError` and `check_command` are the contract's (command checking sits next to
# `Command`); imported above under their own names, they stay importable from here.


def advance_age(age_s: np.ndarray, dt_s: float, seen: np.ndarray,
                respawned: tuple[int, ...]) -> np.ndarray:
    """`Beliefs.age_s` one control step later.

    Args:
        age_s: (N, N) seconds since observer i last measured target j.
        dt_s: the step's length.
        seen: (N, N) bool, the pairs measured at this step.
        respawned: robots teleported back to their start at this step, before the
            measurement: no earlier measurement describes where they reappeared, so they
            are as never measured (``inf``) unless measured now.

    Returns:
        (N, N) a new array (earlier records keep theirs); 0 on the diagonal.
    """
    age = age_s + dt_s
    for p in respawned:
        age[:, p] = np.inf
    age[seen | _diagonal(age.shape[0])] = 0.0  # measured now, or itself: it knows where it is
    return age


@functools.lru_cache(maxsize=8)
def _diagonal(n: int) -> np.ndarray:
    """(n, n) read-only bool identity (one mask per robot count, not `np.fill_diagonal`'s
    Python-level work every step)."""
    eye = np.eye(n, dtype=bool)
    eye.setflags(write=False)
    return eye


@dataclass(frozen=True, eq=False)
class StepRecord:
    """Everything one control step produced; what recorders and adapters read.

    Attributes:
        step: control steps since reset (0 for the state right after reset).
        time_s: simulated time.
        positions_m, velocities_mps: (N, 2) true state after the step.
        desired_velocity_mps: (N, 2) what the robots asked for.
        moves: (N,) the `Move` each robot made, -1 for a velocity command.
        measurements: this step's measurements.
        beliefs: the beliefs after this step's update.
        game: the game's verdict (None right after reset).
        rewards: (N,) rewards of this step.
        pellets_left, power_left: board after the step.
        scared_s: (N,) remaining scared time.
        decisions: per robot, the `Decision` its controller reports (behavior, Q-values,
            TD error, ε; `Controller.last_decision`), None for controllers that report
            none.
    """

    step: int
    time_s: float
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    desired_velocity_mps: np.ndarray
    moves: np.ndarray
    measurements: Measurements
    beliefs: Beliefs
    game: GameStep | None
    rewards: np.ndarray
    pellets_left: np.ndarray
    power_left: np.ndarray
    scared_s: np.ndarray
    decisions: tuple[Decision | None, ...]

    @property
    def done(self) -> bool:
        """True when the episode ended at this step."""
        return self.game is not None and (self.game.terminated or self.game.truncated)


@dataclass(frozen=True)
class EpisodeResult:
    """Summary of one finished episode."""

    seed: int
    outcome: Outcome
    score: float
    steps: int
    time_s: float
    pellets_eaten: int
    pellets_total: int

    @property
    def captured(self) -> bool:
        """True when the pursuers caught the evader."""
        return self.outcome == "captured"


class Simulation:
    """One world's robots, sensors, estimators, controllers and game.

    Args:
        world: a validated world.
        seed: seed of the first episode (default: the world's).
        estimator: estimator name overriding the world's `[estimation] method`.
        controllers: robots (by index) whose controller the caller names instead of
            the world's, each an `assembly.ControllerSpec`: a controller (a `Controller`,
            or any object following `contract.ControllerProtocol`; e.g. a learning
            controller kept across episodes), a `Controller` subclass or a factory taking
            the `ControllerContext` (built with the robot's, whose `Shared` is this
            simulation's), a registered name or ``module:attr`` spec, or a function
            ``Observation -> command``.

    Raises:
        TypeError: for a supplied controller that does not follow the contract (naming
            the robot and what is missing).
        WorldError: for a name or spec that cannot be used.
    """

    def __init__(self, world: World, seed: int | None = None, estimator: str | None = None,
                 controllers: Mapping[int, ControllerSpec] | None = None) -> None:
        interrupts.shield()  # a Ctrl-C never lands inside pymunk (see `interrupts`)
        self.world = world
        #: The arena's grid, shared with every other user of the same arena.
        self.navigation = navigation_grid(world.arena)
        #: What this simulation's controllers share (`contract.Shared`).
        self.shared = Shared()
        self.physics = Physics(world)
        self.game = Game(world)
        self.roles = tuple(r.role for r in world.robots)
        self.estimator_name = estimator or EstimationParams.from_world(world).method
        self._estimator: Estimator | None = None
        #: Every robot's controller (`assembly.build_controllers`: the caller's, else the
        #: world's), all built with this simulation's `shared`.
        self.controllers: list[ControllerProtocol] = build_controllers(
            world, self.navigation, self.shared, controllers)
        #: Which robots are fed the truth (`Controller.uses_truth`, read once, here).
        self.fed_truth: tuple[bool, ...] = tuple(bool(c.uses_truth) for c in self.controllers)
        self.seed = world.seed if seed is None else seed
        self.record: StepRecord | None = None
        self.reset(self.seed)

    @classmethod
    def from_world(cls, world: str | Path | World, seed: int | None = None,
                   **kwargs: object) -> Simulation:
        """Build from a bundled world name, a TOML path or a `World`."""
        w = world if isinstance(world, World) else load_world(world)
        return cls(w, seed=seed, **kwargs)  # type: ignore[arg-type]

    # ----------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> StepRecord:
        """Start a new episode with the given seed (default: the next one)."""
        if seed is None:
            seed = self.seed + 1
        self.seed = seed
        streams = np.random.SeedSequence(seed).spawn(_CONTROLLER_STREAMS + len(self.controllers))
        self.sensor = Sensor(self.world.sensor, self.world.arena.sight_edges_m,
                             np.random.default_rng(streams[_SENSOR_STREAM]))
        if self.estimator_name != "truth":
            try:
                self._estimator = make_estimator(
                    self.estimator_name, self.world,
                    np.random.default_rng(streams[_ESTIMATOR_STREAM]))
            except KeyError as exc:
                raise WorldError(self.world.source, "estimation.method", exc.args[0]) from None
        for k, c in enumerate(self.controllers):
            c.reset(np.random.default_rng(streams[_CONTROLLER_STREAMS + k]))
        self.physics.reset()
        self.game.reset()
        self._speeds: list[float] = self.game.max_speeds_mps().tolist()
        positions, velocities = self.physics.positions_m, self.physics.velocities_mps
        self.own = self.sensor.own_state(positions, velocities)
        board = Board(self.game.pellets_left.copy(), self.game.power_left.copy())
        measurements = self.sensor.measure(positions, board)
        n = self.world.n_robots
        never = np.full((n, n), np.inf)
        np.fill_diagonal(never, 0.0)
        self._age_s = never
        beliefs = self._estimate(self.own, measurements, positions, velocities, predict=False)
        self._observations = [None] * n
        self._decided = ()
        self.record = StepRecord(
            0, 0.0, positions, velocities, np.zeros((n, 2)), np.full(n, -1), measurements,
            beliefs, None, np.zeros(n), board.pellets_left, board.power_left,
            self.game.scared_s.copy(), (None,) * n)
        return self.record

    def _estimate(self, own: OwnState, measurements: Measurements, positions: np.ndarray,
                  velocities: np.ndarray, predict: bool) -> Beliefs:
        if self._estimator is None:
            return truth_beliefs(positions, velocities)
        if predict:
            # A respawn is on the board everyone sees: no one's old measurement holds.
            respawned = measurements.board.respawned if measurements.board else ()
            self._estimator.predict(own, self.world.physics.control_dt_s)
            self._age_s = advance_age(self._age_s, self.world.physics.control_dt_s,
                                      measurements.seen, respawned)
        else:
            self._estimator.reset(own)
            self._age_s = advance_age(self._age_s, 0.0, measurements.seen, ())
        self._estimator.update(own, measurements)
        return self._estimator.beliefs().with_age(self._age_s)

    _age_s: np.ndarray

    def observation(self, index: int) -> Observation:
        """What robot `index` knows now (its controller's input).

        Built once per step and robot: the observation a step led to (its learners'
        feedback) is the one the next step's decision reads.
        """
        rec = self.record
        assert rec is not None
        if self._observed_record is not rec or self._observed_own is not self.own:
            # The state was replaced since the cache was filled (e.g. by a test): rebuild.
            self._observed_record, self._observed_own = rec, self.own
            self._observations = [None] * len(self._observations)
        obs = self._observations[index]
        if obs is not None:
            return obs
        batch = self._truth() if self.fed_truth[index] else rec.beliefs
        beliefs = BeliefRow.from_beliefs(batch, index)  # its own row only
        obs = Observation.of_row(index, self.roles[index], self.own.position_m[index],
                                 self.own.velocity_mps[index], beliefs, rec.pellets_left,
                                 rec.power_left, rec.scared_s, self._speeds[index],
                                 rec.time_s, rec.game is not None and rec.game.terminated)
        self._observations[index] = obs
        return obs

    _observations: list[Observation | None]
    _observed_record: StepRecord | None = None
    _observed_own: OwnState | None = None

    def _truth(self) -> Beliefs:
        rec = self.record
        assert rec is not None
        if self._truth_cache is None:
            self._truth_cache = truth_beliefs(rec.positions_m, rec.velocities_mps)
        return self._truth_cache

    _truth_cache: Beliefs | None = None

    def step(self, commands: Mapping[int, Command] | None = None) -> StepRecord:
        """Advance one control step: `decide`, `advance`, `learn`.

        Args:
            commands: commands for robots the caller drives (by index: a `Move` or a
                velocity (vx, vy) in m/s, see `check_command`); every other robot asks its
                controller.

        Returns:
            The step's record (also kept as `self.record`).

        Raises:
            CommandError: a command no robot can carry out (nothing has moved then).
            KeyboardInterrupt: a Ctrl-C held back from pymunk or that a finalizer swallowed
                (see `interrupts`).
        """
        interrupts.raise_if_lost()
        self._check_running()
        checked: dict[int, Command] = {}
        if commands:
            # Checked before anyone decides: a refused step leaves the episode as it was.
            for i, c in commands.items():
                checked[int(i)] = check_command(self.world, i, c)  # type: ignore[call-overload]
        decided = self.decide(checked)
        record = self._advance([checked[i] if i in checked else decided[i]
                                for i in range(self.world.n_robots)])
        self.learn(record)
        return record

    def _check_running(self) -> None:
        rec = self.record
        if rec is None or rec.done:
            raise RuntimeError("the episode is over; call reset() first")

    def decide(self, driven: Collection[int] = ()) -> dict[int, Command]:
        """The commands of the robots the simulation's controllers drive, now.

        Every robot not in `driven` asks its controller for a command from its
        `observation`, in world order. The robots that decided here are the ones `learn`
        gives feedback to after the next `advance`.

        Args:
            driven: indices of the robots the caller commands itself (not asked).

        Returns:
            {robot index: command} for every robot not in `driven`, in world order.

        Raises:
            RuntimeError: when the episode is over (call `reset` first).
        """
        self._check_running()
        decided: dict[int, Command] = {}
        for i in range(self.world.n_robots):
            if i not in driven:
                decided[i] = self.controllers[i].decide(self.observation(i))
        self._decided = tuple(decided)
        return decided

    _decided: tuple[int, ...] = ()

    def advance(self, commands: Mapping[int, Command]) -> StepRecord:
        """Carry out one command per robot: physics → game → sensing → estimation → ages.

        What every client of the loop shares: `step` (with `decide` and `learn` around
        it), the envs, and the batched core's reference. No controller is asked and none
        learns here.

        Args:
            commands: a command for every robot (by index: a `Move` or a velocity (vx, vy)
                in m/s, see `check_command`), e.g. `decide`'s merged with the caller's.

        Returns:
            The step's record (also kept as `self.record`).

        Raises:
            CommandError: a command no robot can carry out, or a robot without one
                (nothing has moved then).
            RuntimeError: when the episode is over.
        """
        interrupts.raise_if_lost()
        self._check_running()
        checked = {int(i): check_command(self.world, i, c)  # type: ignore[call-overload]
                   for i, c in commands.items()}
        missing = [i for i in range(self.world.n_robots) if i not in checked]
        if missing:
            names = ", ".join(f"{i} ({self.world.robots[i].name})" for i in missing)
            raise CommandError(f"advance() needs a command for every robot; none for "
                               f"{names} (decide() gives the controllers' commands)")
        return self._advance([checked[i] for i in range(self.world.n_robots)])

    def _advance(self, commands: list[Command]) -> StepRecord:
        """`advance` of checked commands, one per robot in world order."""
        rec = self.record
        assert rec is not None
        n = self.world.n_robots
        speeds = self._speeds
        # Per-robot rows in plain lists, made arrays once: cheaper than item assignment.
        desired_rows: list[object] = [None] * n
        move_list = [-1] * n
        own_xy = self.own.position_m.tolist()
        for i, command in enumerate(commands):
            if isinstance(command, np.ndarray) and command.shape == (2,):
                desired_rows[i] = command
            else:
                move = move_list[i] = int(command)
                desired_rows[i] = self.navigation.move_velocity_xy(move, own_xy[i][0],
                                                                   own_xy[i][1], speeds[i])
        desired = np.array(desired_rows, dtype=np.float64)
        moves = np.array(move_list)
        self.physics.step(desired, np.array(speeds))
        outcome = self.game.step(self.physics.positions_m)
        for p in outcome.events.pursuers_eaten:
            self.physics.place(p, np.asarray(self.world.robots[p].start_m))
        positions, velocities = self.physics.positions_m, self.physics.velocities_mps
        self.own = self.sensor.own_state(positions, velocities)
        board = Board(self.game.pellets_left.copy(), self.game.power_left.copy(),
                      outcome.events.pursuers_eaten)
        measurements = self.sensor.measure(positions, board)
        beliefs = self._estimate(self.own, measurements, positions, velocities, predict=True)
        rewards = outcome.rewards(self.roles)
        self._truth_cache = None
        self._speeds = self.game.max_speeds_mps().tolist()
        self.record = StepRecord(
            rec.step + 1, self.game.time_s, positions, velocities, desired, moves, measurements,
            beliefs, outcome, rewards, board.pellets_left, board.power_left,
            self.game.scared_s.copy(),
            tuple(c.last_decision for c in self.controllers))
        return self.record

    def learn(self, record: StepRecord) -> None:
        """The learners' feedback for the step `record` is of: each robot that `decide`
        asked before it gets its reward and the observation the step led to (controllers
        that do not learn are skipped).

        Args:
            record: the record `advance` just returned (the current `self.record`).

        Raises:
            ValueError: for a record that is not the simulation's current one.
        """
        if record is not self.record:
            raise ValueError("learn() takes the record advance() just returned")
        decided, self._decided = self._decided, ()
        done = record.done
        rewards = record.rewards
        for i in decided:
            controller = self.controllers[i]
            if controller.learns:
                controller.feedback(float(rewards[i]), self.observation(i), done)

    def run_episode(self, seed: int | None = None) -> EpisodeResult:
        """Reset with `seed` and play until the episode ends."""
        self.reset(seed)
        rec = self.record
        assert rec is not None
        while not rec.done:
            rec = self.step()
        return self.result()

    def result(self) -> EpisodeResult:
        """Summary of the episode that just ended."""
        rec = self.record
        assert rec is not None and rec.game is not None and rec.game.outcome is not None
        total = len(self.world.arena.pellets_m)
        return EpisodeResult(self.seed, rec.game.outcome, rec.game.score, rec.step, rec.time_s,
                             int(total - rec.pellets_left.sum()), total)
