"""Stage 5 — behavior selection: φ(s) → behavior b by linear Q-learning (paper eq. 8, 25–27).

API (stable; the gymnasium/PettingZoo adapters and the experiments build on it):

* ``LearningParams.from_world(world)``: the ``[learning]`` table as a frozen dataclass.
* ``LinearQ(feature_names, behavior_names, params)``: Q(s, b) = θ_b · φ(s) with ``theta``
  (B, F); ``q(phi)``, ``select(q, rng, epsilon)`` (ε-greedy, random tie-break),
  ``update(phi, b, target) -> δ``, ``td_target(reward, phi_next, discount, terminal)``,
  schedules ``epsilon`` / ``alpha`` (from ``episodes``, the episodes it has finished).
* ``LearningController(ctx, learner, learning=True, uses_truth=False)``: a `Controller`
  (`contract`) with a learner inside: features → LinearQ → BehaviorSet → command.
  ``feedback(reward, obs, done, truncated=None)`` does the TD update; ``last_decision``
  is a `contract.Decision` (behavior, q, td_error, epsilon); ``learning=False`` freezes
  it (ε = 0); ``uses_truth=True`` feeds it the true state (the truth-fed ablation).
* ``BehaviorController(ctx, choice)``: a fixed behavior (``choice`` a name) or a uniformly
  random one every k steps (``choice=None``): the baselines of phase 2.
* ``LearnerTeam(world, role)``: the learners of one role (one shared θ or one per robot),
  its controllers' factories for a simulation's assembly (``factories(learning=True,
  uses_truth=False)``) or the controllers themselves (``controllers(navigation, ...)``), and
  self-describing weights files: ``save(path)``,
  ``LearnerTeam.load(path, world, role)`` (``WeightsError`` when the file does not match).

The TD update (eq. 25–27), per decision: δ = G + γᵏ·max_b' Q(s', b') − Q(s, b), where G is
the discounted sum of the k rewards since the decision (SMDP Q-learning when a behavior is
held k = `persistence_steps` steps; k = 1 is the paper's one-step rule); δ = G − Q(s, b)
when the episode terminated (capture or board cleared). A time-limit truncation is not a
terminal state: it bootstraps. θ_b ← θ_b + α·δ·φ(s), divided by φ·φ when
`normalized_step` is on (normalized LMS: α is then the fraction of δ corrected, whatever
the number of features). Rewards are multiplied by `reward_scale` before learning;
reported Q-values and TD errors are in score points. θ starts with every Q-value at the
role's `pursuer_initial_q` / `evader_initial_q` points (its bias weights; 0 is the paper's
θ = 0); above the returns, optimistic, it makes the greedy choice try every behavior
(Sutton & Barto §2.6).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from robopursuit.assembly import build_controller
from robopursuit.behaviors import BehaviorParams, BehaviorSet
from robopursuit.contract import (
    Command,
    Controller,
    ControllerContext,
    Decision,
    Observation,
    Shared,
)
from robopursuit.features import FEATURE_NAMES, FeatureMap
from robopursuit.files import read_json_object, write_json_atomic
from robopursuit.navigation import NavigationGrid
from robopursuit.world import Role, World

WEIGHTS_FORMAT = "robopursuit-weights"
WEIGHTS_VERSION = 1


class LearningDiverged(ArithmeticError):
    """Learning went non-finite: θ or a TD error overflowed (extreme α or reward scale)."""


class WeightsError(ValueError):
    """A weights file that cannot be used with this world (what differs, and how)."""


@dataclass(frozen=True)
class LearningParams:
    """The ``[learning]`` table (see `world.SCHEMA` for each field's meaning)."""

    alpha: float
    alpha_end: float
    alpha_schedule: str
    alpha_decay_episodes: int
    normalized_step: bool
    gamma: float
    epsilon: float
    epsilon_end: float
    epsilon_schedule: str
    epsilon_decay_episodes: int
    persistence_steps: int
    share_pursuers: bool
    reward_scale: float
    pursuer_initial_q: float
    evader_initial_q: float

    @classmethod
    def from_world(cls, world: World) -> LearningParams:
        """The world's validated ``[learning]`` table."""
        return cls(**world.params["learning"])

    def initial_q(self, role: Role) -> float:
        """Q-value (score points) every behavior of a `role` learner starts from."""
        return self.pursuer_initial_q if role == "pursuer" else self.evader_initial_q


def schedule(start: float, end: float, kind: str, episodes: int, episode: int) -> float:
    """A decaying hyper-parameter at `episode` (0-based).

    ``constant``: `start`. ``linear``: straight from `start` to `end` over `episodes`,
    then `end`. ``exponential``: `end` + (`start` − `end`)·0.01^(episode / episodes), i.e.
    within 1 % of the way to `end` after `episodes`.
    """
    if kind == "constant":
        return start
    frac = episode / max(episodes, 1)
    if kind == "linear":
        return end + (start - end) * max(0.0, 1.0 - frac)
    if kind == "exponential":
        return end + (start - end) * 0.01 ** frac
    raise ValueError(f"unknown schedule {kind!r}")


class LinearQ:
    """Q(s, b) = θ_b · φ(s), ε-greedy, with the TD update of eq. 25–27.

    Args:
        feature_names: names of φ's entries (travel with the weights).
        behavior_names: names of the behaviors, one weight vector each.
        params: hyper-parameters.
        theta: (B, F) initial weights (default: zeros but the ``bias`` column, which
            starts at ``initial_q · reward_scale``, so every Q-value starts at
            `initial_q` points).
        initial_q: the starting Q-value in score points, when `theta` is not given
            (`LearningParams.initial_q` of the learner's role).

    Attributes:
        theta: (B, F) float64 weights.
        episodes: episodes finished (drives the ε and α schedules).
        updates: TD updates made.
    """

    def __init__(self, feature_names: Sequence[str], behavior_names: Sequence[str],
                 params: LearningParams, theta: np.ndarray | None = None,
                 initial_q: float = 0.0) -> None:
        self.feature_names = tuple(feature_names)
        self.behavior_names = tuple(behavior_names)
        self.params = params
        shape = (len(self.behavior_names), len(self.feature_names))
        if theta is None:
            theta = np.zeros(shape)
            # Q(s, b) = initial_q for every s and b. Optimistic (at or above the returns), the
            # greedy choice tries each behavior until its value has come down; from zero,
            # below every return the pursuers earn, the first behavior to earn anything
            # would keep winning while the others wait for ε (a lock-in measured on
            # `classic`: one behavior at 97 % of decisions from the second episode on).
            if "bias" in self.feature_names:
                theta[:, self.feature_names.index("bias")] = initial_q * params.reward_scale
        self.theta = np.array(theta, dtype=np.float64)
        if self.theta.shape != shape:
            raise ValueError(f"theta has shape {self.theta.shape}, expected {shape}")
        self.episodes = 0
        self.updates = 0
        self._members: list[int] = []
        self._finished: set[int] = set()

    @property
    def epsilon(self) -> float:
        """Exploration rate of the current episode."""
        p = self.params
        return schedule(p.epsilon, p.epsilon_end, p.epsilon_schedule,
                        p.epsilon_decay_episodes, self.episodes)

    @property
    def alpha(self) -> float:
        """Learning rate of the current episode."""
        p = self.params
        return schedule(p.alpha, p.alpha_end, p.alpha_schedule, p.alpha_decay_episodes,
                        self.episodes)

    def q(self, phi: np.ndarray) -> np.ndarray:
        """(B,) Q-values of every behavior for features `phi` (F,)."""
        return self.theta @ phi

    def select(self, q: np.ndarray, rng: np.random.Generator, epsilon: float) -> int:
        """ε-greedy: a uniformly random behavior with probability ε, else the best one
        (ties broken uniformly). Always draws one uniform number first, so the stream
        a generator follows does not depend on ε."""
        explore = rng.random() < epsilon
        if explore:
            return int(rng.integers(len(q)))
        values = q.tolist()  # a handful of behaviors: plain floats beat NumPy calls here
        top = max(values) - 1e-12
        best = [b for b, v in enumerate(values) if v >= top]
        return best[0] if len(best) == 1 else best[int(rng.integers(len(best)))]

    def td_target(self, reward: float, phi_next: np.ndarray | None, discount: float,
                  terminal: bool) -> float:
        """r + discount · max_b' Q(s', b'), or r alone at a terminal state (eq. 26)."""
        if terminal or phi_next is None:
            return reward
        return reward + discount * float(self.q(phi_next).max())

    def update(self, phi: np.ndarray, behavior: int, target: float) -> float:
        """θ_b ← θ_b + α·δ·φ (÷ φ·φ when normalized); returns δ = target − Q(s, b)."""
        delta = target - float(self.theta[behavior] @ phi)
        if not math.isfinite(delta):  # θ overflowed: stop before NaN reaches any decision
            raise LearningDiverged(f"the TD error of behavior {behavior} is {delta}")
        step = self.alpha * delta
        if self.params.normalized_step:
            step /= max(float(phi @ phi), 1e-12)
        if not math.isfinite(step):
            raise LearningDiverged(f"the step of behavior {behavior} is {step}")
        self.theta[behavior] += step * phi
        self.updates += 1
        return delta

    # -- episode bookkeeping for shared learners ----------------------------------------

    def attach(self, member: object) -> None:
        """Register a controller that uses this learner (for episode counting)."""
        self._members.append(id(member))

    def end_episode(self, member: object) -> None:
        """`member` finished its episode; once every member has, the episode counts."""
        self._finished.add(id(member))
        if len(self._finished) >= max(len(set(self._members)), 1):
            self.episodes += 1
            self._finished.clear()

    def state(self) -> dict[str, Any]:
        """JSON-ready weights and counters (floats round-trip exactly through JSON)."""
        return {"theta": self.theta.tolist(), "episodes": self.episodes,
                "updates": self.updates}

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Restore what `state` returned.

        Raises:
            WeightsError: θ of another shape, or not all finite numbers.
        """
        try:
            theta = np.array(state["theta"], dtype=np.float64)
        except (TypeError, ValueError):
            raise WeightsError("theta is not a table of numbers (a null or a text in it?)"
                               ) from None
        if not np.isfinite(theta).all():
            raise WeightsError("theta holds NaN, infinite or null values (written by a "
                               "learning run that diverged?); weights must be finite numbers")
        if theta.shape != self.theta.shape:
            raise WeightsError(f"theta has shape {theta.shape}, expected {self.theta.shape}")
        self.theta = theta
        self.episodes = int(state["episodes"])
        self.updates = int(state.get("updates", 0))


def _terminal(obs: Observation, reward: float, world: World) -> bool:
    """Whether a finished episode *terminated* (capture, board cleared) rather than hit the
    time limit, when the caller did not say.

    Before the limit an episode can only end by terminating. At the limit the game calls
    it a truncation unless the board was cleared or a capture happened in that same step;
    a capture moves the score by `capture_points`, which in the bundled worlds no other
    event in one step does (a world whose scared-pursuer points come near the capture
    points would fool it; the simulation's observations carry the game's verdict).
    """
    game = world.game
    if obs.time_s < game.time_limit_s - 0.5 * world.physics.control_dt_s:
        return True
    if not obs.pellets_left.any():
        return True
    swing = abs(game.capture_points)
    if swing == 0:
        return False
    captured_reward = -game.capture_points if obs.role == "pursuer" else game.capture_points
    return (reward * math.copysign(1.0, captured_reward)) >= 0.5 * swing


class LearningController(Controller):
    """A controller with a learner inside: features → LinearQ → BehaviorSet → command.

    Every `persistence_steps` control steps it computes φ(s), updates θ for the previous
    decision (SMDP TD update with the rewards gathered since), and picks a behavior
    ε-greedily; in between, the chosen behavior keeps driving.

    Args:
        ctx: the robot's context.
        learner: the `LinearQ` (shared between pursuers when parameters are shared).
        learning: False freezes θ and makes the choice greedy (ε = 0), for evaluation.
        features, behaviors: prebuilt ones (default: built from the world).
        uses_truth: observe the true state of every robot instead of beliefs
            (`Controller.uses_truth`; the experiments' truth-fed learners).
    """

    def __init__(self, ctx: ControllerContext, learner: LinearQ, learning: bool = True,
                 features: FeatureMap | None = None,
                 behaviors: BehaviorSet | None = None, uses_truth: bool = False) -> None:
        self.ctx = ctx
        self.uses_truth = uses_truth
        self.world = ctx.world
        self.index = ctx.index
        self.features = features or FeatureMap(ctx.world, ctx.navigation, ctx.index)
        self.behaviors = behaviors or BehaviorSet(ctx.world, ctx.navigation, ctx.index)
        if learner.feature_names != self.features.names:
            raise WeightsError("the learner's features do not match this robot's: "
                               f"{list(learner.feature_names)} vs {list(self.features.names)}")
        if learner.behavior_names != self.behaviors.names:
            raise WeightsError("the learner's behaviors do not match this robot's: "
                               f"{list(learner.behavior_names)} vs {list(self.behaviors.names)}")
        self.learner = learner
        learner.attach(self)
        self.learning = learning
        params = learner.params
        self.k = params.persistence_steps
        self.gamma = params.gamma
        self.scale = params.reward_scale
        self.last_decision: Decision | None = None
        self.decisions = np.zeros(len(self.behaviors), dtype=np.int64)
        self.td_abs_sum = 0.0
        self.td_count = 0
        self.reset(np.random.default_rng(0))

    @property
    def learns(self) -> bool:
        """The simulation skips `feedback` for a frozen controller."""
        return self.learning

    def reset(self, rng: np.random.Generator) -> None:
        """Start of an episode."""
        self.rng = rng
        self.behaviors.reset(rng)
        self._phi: np.ndarray | None = None
        self._b = -1
        self._held = 0
        self._return = 0.0
        self._discount = 1.0
        self.last_decision = None
        self.decisions[:] = 0
        self.td_abs_sum = 0.0
        self.td_count = 0

    def decide(self, obs: Observation) -> Command:
        """Choose a behavior every k steps (updating θ first), and let it drive."""
        if self._b < 0 or self._held >= self.k:
            phi = self.features(obs)
            q = self.learner.q(phi)
            td = None
            if self.learning and self._phi is not None:
                target = self._return + self._discount * float(q.max())
                td = self._update(target)
                q = self.learner.q(phi)
            epsilon = self.learner.epsilon if self.learning else 0.0
            b = self.learner.select(q, self.rng, epsilon)
            self._phi, self._b, self._held = phi, b, 0
            self._return, self._discount = 0.0, 1.0
            self.decisions[b] += 1
            names = self.behaviors.names
            self.last_decision = Decision(
                names[b], dict(zip(names, (q / self.scale).tolist(), strict=True)), td,
                epsilon)
        self._held += 1
        return self.behaviors.command(self._b, obs)

    def _update(self, target: float) -> float:
        assert self._phi is not None
        delta = self.learner.update(self._phi, self._b, target) / self.scale
        self.td_abs_sum += abs(delta)
        self.td_count += 1
        return delta

    def feedback(self, reward: float, obs: Observation, done: bool,
                 truncated: bool | None = None) -> None:
        """Gather the step's reward; at the episode's end, the final TD update.

        Args:
            reward: this step's reward (score points).
            obs: the observation the step led to.
            done: the episode ended.
            truncated: it ended by the time limit (bootstrap); None: the game's verdict
                the observation carries (`Observation.terminated`), else inferred
                (`_terminal`, for observations built by hand).
        """
        if not self.learning or self._phi is None:
            if done and self.learning:
                self.learner.end_episode(self)
            return
        self._return += self._discount * reward * self.scale
        self._discount *= self.gamma
        if not done:
            return
        if truncated is not None:
            terminal = not truncated
        elif obs.terminated is not None:
            terminal = obs.terminated
        else:
            terminal = _terminal(obs, reward, self.world)
        target = self._return
        if not terminal:
            target += self._discount * float(self.learner.q(self.features(obs)).max())
        td = self._update(target)
        if self.last_decision is not None:
            self.last_decision = replace(self.last_decision, td_error=td)
        self._phi = None
        self.learner.end_episode(self)


class BehaviorController(Controller):
    """Scripted behavior selection: always one behavior, or a uniformly random one every
    `persistence_steps` steps. The baselines that show what learning to select adds.

    Args:
        ctx: the robot's context.
        choice: a behavior name, or None for a uniformly random choice.
        behaviors: a prebuilt set (default: the world's list for the role).
    """

    learns = False

    def __init__(self, ctx: ControllerContext, choice: str | None,
                 behaviors: BehaviorSet | None = None) -> None:
        self.ctx = ctx
        self.behaviors = behaviors or BehaviorSet(ctx.world, ctx.navigation, ctx.index)
        if choice is not None and choice not in self.behaviors.names:
            raise ValueError(f"behavior {choice!r} is not among {list(self.behaviors.names)}")
        self.choice = None if choice is None else self.behaviors.names.index(choice)
        self.k = LearningParams.from_world(ctx.world).persistence_steps
        self.last_decision: Decision | None = None
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        """Start of an episode."""
        self.rng = rng
        self.behaviors.reset(rng)
        self._b = -1
        self._held = 0

    def choose(self, obs: Observation) -> int:
        """The behavior (its index) for the next `persistence_steps` steps: the fixed one,
        or a uniformly random one. Override for a scripted rule of the state."""
        del obs
        if self.choice is not None:
            return self.choice
        return int(self.rng.integers(len(self.behaviors)))

    def decide(self, obs: Observation) -> Command:
        """The scripted behavior's move."""
        if self._b < 0 or self._held >= self.k:
            self._b = self.choose(obs)
            self._held = 0
            self.last_decision = Decision(self.behaviors.names[self._b], {}, None, 0.0)
        self._held += 1
        return self.behaviors.command(self._b, obs)

    def feedback(self, reward: float, obs: Observation, done: bool) -> None:
        del reward, obs, done  # scripted: nothing to learn


def behavior_controller(ctx: ControllerContext, choice: str) -> BehaviorController:
    """The controller ``behavior:CHOICE`` names (``--pursuers behavior:flank``, a world's
    ``controller = "behavior:flank"``, the experiments' fixed rows): always behavior
    `choice`, or with ``uniform`` a uniformly random one every `persistence_steps` steps.

    The robot's behavior set is the world's list for its role, so ``behavior:NAME`` plays
    exactly what the experiments' ``behavior:NAME`` rows play; a behavior the list lacks
    gets a set of its own.
    """
    if choice == "uniform":
        return BehaviorController(ctx, None)
    names = BehaviorParams.from_world(ctx.world).names(ctx.world.robots[ctx.index].role)
    if choice in names:
        return BehaviorController(ctx, choice)
    return BehaviorController(ctx, choice,
                              BehaviorSet(ctx.world, ctx.navigation, ctx.index, (choice,)))


# ----------------------------------------------------------------------------------------
# Teams of learners and their weights files
# ----------------------------------------------------------------------------------------


class LearnerTeam:
    """The learners of one role: one shared `LinearQ`, or one per robot.

    The evader is always one learner; pursuers share one θ when the world's
    `share_pursuers` is on (parameter sharing), else each has its own.

    Args:
        world: the world.
        role: "pursuer" or "evader".
    """

    def __init__(self, world: World, role: Role) -> None:
        self.world = world
        self.role = role
        self.indices: tuple[int, ...] = (world.pursuer_indices if role == "pursuer"
                                         else (world.evader_index,))
        self.params = LearningParams.from_world(world)
        self.shared = role == "evader" or self.params.share_pursuers
        self.feature_names = FEATURE_NAMES[role]
        self.behavior_names = BehaviorParams.from_world(world).names(role)
        n = 1 if self.shared else len(self.indices)
        self.learners = [LinearQ(self.feature_names, self.behavior_names, self.params,
                                 initial_q=self.params.initial_q(role))
                         for _ in range(n)]

    def learner_of(self, index: int) -> LinearQ:
        """The learner robot `index` uses."""
        return self.learners[0 if self.shared else self.indices.index(index)]

    @property
    def episodes(self) -> int:
        """Episodes the team has learned from."""
        return self.learners[0].episodes

    def factories(self, learning: bool = True, uses_truth: bool = False
                  ) -> dict[int, Callable[[ControllerContext], LearningController]]:
        """A factory ``ctx -> LearningController`` for every robot of the role, by index:
        what a simulation's assembly builds (``Simulation(world, controllers=...)``).

        Call it once per simulation: each controller registers with its learner, which
        counts an episode once all its controllers have finished it. A shared learner
        is put in the context's `contract.Shared` (the key `make_learning_controller`
        reads), so a robot of the same simulation named ``learning`` uses it too.
        `uses_truth` feeds them the true state instead of beliefs.
        """
        for q in self.learners:
            q._members.clear()
            q._finished.clear()

        def factory(index: int) -> Callable[[ControllerContext], LearningController]:
            def build(ctx: ControllerContext) -> LearningController:
                learner = self.learner_of(index)
                if self.shared and self.role == "pursuer":
                    kept = ctx.shared.get(shared_learner_key(self.role), lambda: learner)
                    if kept is not learner:
                        raise ValueError(
                            "the pursuers share one learner (share_pursuers), but another "
                            "was built for this simulation before this team's; give the "
                            "team every learning pursuer")
                return LearningController(ctx, learner, learning=learning,
                                          uses_truth=uses_truth)
            return build

        return {i: factory(i) for i in self.indices}

    def controllers(self, navigation: NavigationGrid, learning: bool = True,
                    uses_truth: bool = False) -> dict[int, LearningController]:
        """A fresh `LearningController` for every robot of the role, by index (`factories`,
        built for one simulation: ``Simulation(world, controllers=team.controllers(nav))``).
        """
        shared = Shared()
        return {i: build_controller(f, ControllerContext(self.world, navigation, i, shared))
                for i, f in self.factories(learning, uses_truth).items()}  # type: ignore[misc]

    # -- weights files -----------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Self-describing weights: what they are for, how they were learned, and θ."""
        from robopursuit.version import __version__

        return {
            "format": WEIGHTS_FORMAT, "format_version": WEIGHTS_VERSION,
            "package_version": __version__, "world": self.world.name,
            "role": self.role, "robots": [self.world.robots[i].name for i in self.indices],
            "shared": self.shared, "feature_names": list(self.feature_names),
            "behavior_names": list(self.behavior_names),
            "hyperparameters": asdict(self.params),
            "learners": [q.state() for q in self.learners],
        }

    def load_dict(self, data: Mapping[str, Any], source: str = "<weights>",
                  check_world: bool = True) -> None:
        """Load weights produced by `to_dict`, after checking they fit this world.

        Raises:
            WeightsError: naming the first thing that does not match.
        """
        def bad(what: str) -> WeightsError:
            return WeightsError(f"{source}: {what}")

        if not isinstance(data, Mapping) or data.get("format") != WEIGHTS_FORMAT:
            raise bad(f"not a robopursuit weights file (no \"format\": \"{WEIGHTS_FORMAT}\")")
        if data.get("format_version") != WEIGHTS_VERSION:
            raise bad(f"weights format version {data.get('format_version')!r}; this version "
                      f"of robopursuit reads version {WEIGHTS_VERSION}")
        checks = [
            ("role", data.get("role"), self.role),
            ("feature names", data.get("feature_names"), list(self.feature_names)),
            ("behavior names", data.get("behavior_names"), list(self.behavior_names)),
            ("parameter sharing", data.get("shared"), self.shared),
            ("robots", data.get("robots"), [self.world.robots[i].name for i in self.indices]),
        ]
        if check_world:
            checks.insert(0, ("world", data.get("world"), self.world.name))
        for what, found, expected in checks:
            if found != expected:
                raise bad(f"the weights were learned for {what} {found!r}, but this world "
                          f"({self.world.name}) has {expected!r}")
        states = data.get("learners")
        if not isinstance(states, list) or len(states) != len(self.learners):
            raise bad(f"expected {len(self.learners)} weight sets, found "
                      f"{len(states) if isinstance(states, list) else states!r}")
        try:
            for q, state in zip(self.learners, states, strict=True):
                q.load_state(state)
        except (KeyError, TypeError, ValueError) as exc:
            raise bad(f"malformed weights ({exc})") from None

    def save(self, path: str | Path) -> None:
        """Write the weights file atomically (temporary file, then rename)."""
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path, world: World, role: Role,
             check_world: bool = True) -> LearnerTeam:
        """A team for `world` with the weights of file `path`.

        Raises:
            WeightsError: unreadable file, or weights that do not fit the world.
        """
        team = cls(world, role)
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise WeightsError(f"{path}: no such weights file") from None
        except (OSError, ValueError) as exc:
            raise WeightsError(f"{path}: cannot read weights ({exc})") from None
        team.load_dict(data, str(path), check_world=check_world)
        return team


# ----------------------------------------------------------------------------------------
# The "learning" entry of the controller registries
# ----------------------------------------------------------------------------------------

def shared_learner_key(role: Role) -> tuple[str, Role]:
    """The key of a role's shared `LinearQ` in a simulation's `contract.Shared`."""
    return ("learning.LinearQ", role)


def make_learning_controller(ctx: ControllerContext) -> LearningController:
    """A learning controller starting from θ = 0 and learning online (the registry's
    ``learning``). Pursuers of one simulation share a learner when the world says so:
    the one kept in the context's `contract.Shared` (one per simulation)."""
    role = ctx.world.robots[ctx.index].role
    params = LearningParams.from_world(ctx.world)
    names = FEATURE_NAMES[role], BehaviorParams.from_world(ctx.world).names(role)
    q0 = params.initial_q(role)
    if role == "pursuer" and params.share_pursuers:
        learner = ctx.shared.get(shared_learner_key(role),
                                 lambda: LinearQ(*names, params, initial_q=q0))
    else:
        learner = LinearQ(*names, params, initial_q=q0)
    return LearningController(ctx, learner)


__all__ = [
    "BehaviorController",
    "LearnerTeam",
    "LearningController",
    "LearningDiverged",
    "LearningParams",
    "LinearQ",
    "WeightsError",
    "behavior_controller",
    "make_learning_controller",
    "read_json_object",
    "schedule",
    "shared_learner_key",
    "write_json_atomic",
]
