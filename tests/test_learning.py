"""Linear Q-learning of behaviors: the TD update by hand, SMDP persistence, terminal vs
truncated episodes, schedules, and self-describing weights files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from robopursuit.contract import ControllerContext, Decision, Observation
from robopursuit.estimation import truth_beliefs
from robopursuit.learning import (
    LearnerTeam,
    LearningController,
    LearningParams,
    LinearQ,
    WeightsError,
    schedule,
)
from robopursuit.navigation import NavigationGrid
from robopursuit.simulation import Simulation


def _params(**kw) -> LearningParams:
    base = dict(alpha=0.5, alpha_end=0.5, alpha_schedule="constant", alpha_decay_episodes=1,
                normalized_step=False, gamma=0.9, epsilon=0.0, epsilon_end=0.0,
                epsilon_schedule="constant", epsilon_decay_episodes=1, persistence_steps=1,
                share_pursuers=True, reward_scale=1.0, pursuer_initial_q=0.0,
                evader_initial_q=0.0)
    base.update(kw)
    return LearningParams(**base)


def test_td_update_matches_a_hand_computed_example() -> None:
    q = LinearQ(["a", "b", "bias"], ["x", "y"], _params(),
                theta=np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]))
    phi = np.array([1.0, 0.5, 1.0])
    phi_next = np.array([0.0, 1.0, 0.0])
    assert q.q(phi).tolist() == [1.0, 1.0]
    # Non-terminal: target = r + γ max Q(s') = 1 + 0.9 * 2 = 2.8; δ = 2.8 − 1 = 1.8.
    target = q.td_target(1.0, phi_next, 0.9, terminal=False)
    assert target == pytest.approx(2.8)
    delta = q.update(phi, 0, target)
    assert delta == pytest.approx(1.8)
    # θ_x ← θ_x + α δ φ = [1, 0, 0] + 0.5 * 1.8 * [1, 0.5, 1].
    np.testing.assert_allclose(q.theta[0], [1.9, 0.45, 0.9])
    np.testing.assert_allclose(q.theta[1], [0.0, 2.0, 0.0])  # other behaviors untouched
    # Terminal: target = r alone; Q(s, y) = 1.0, r = 3 → δ = 2.
    target = q.td_target(3.0, phi_next, 0.9, terminal=True)
    assert target == 3.0
    assert q.update(phi, 1, target) == pytest.approx(2.0)
    np.testing.assert_allclose(q.theta[1], [1.0, 2.5, 1.0])


def test_normalized_step_divides_by_phi_dot_phi() -> None:
    q = LinearQ(["a", "b", "bias"], ["x"], _params(normalized_step=True, alpha=1.0))
    phi = np.array([1.0, 0.5, 1.0])
    q.update(phi, 0, 4.5)
    # δ = 4.5, φ·φ = 2.25: θ = 4.5 / 2.25 φ = 2 φ, and with α = 1 Q(s) hits the target.
    np.testing.assert_allclose(q.theta[0], 2.0 * phi)
    assert q.q(phi)[0] == pytest.approx(4.5)


def test_initial_q_sets_every_behaviors_value_through_the_bias() -> None:
    """θ starts with bias weights initial_q · reward_scale and zeros elsewhere: Q(s, b) =
    initial_q · reward_scale for every φ with bias 1 (reported Q = initial_q points)."""
    q = LinearQ(["a", "b", "bias"], ["x", "y", "z"], _params(reward_scale=0.01),
                initial_q=500.0)
    np.testing.assert_array_equal(q.theta, [[0.0, 0.0, 5.0]] * 3)
    for phi in (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.3, 1.0])):
        np.testing.assert_array_equal(q.q(phi), [5.0, 5.0, 5.0])
    # A given θ is kept as is; without a bias feature there is nothing to set.
    given = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(LinearQ(["a", "b", "bias"], ["x"], _params(), theta=given,
                                          initial_q=9.0).theta, given)
    np.testing.assert_array_equal(LinearQ(["a"], ["x"], _params(), initial_q=9.0).theta, [[0.0]])


def test_optimistic_start_tries_every_behavior_greedily() -> None:
    """With Q above every return, the greedy choice (ε = 0) moves on to another behavior
    each time the one tried falls to what it earned: every behavior is tried before any
    is tried twice (a zero start keeps the first one that earns anything)."""
    phi = np.array([1.0])
    for initial_q, distinct in ((10.0, 4), (0.0, 1)):
        q = LinearQ(["bias"], ["w", "x", "y", "z"], _params(alpha=1.0), initial_q=initial_q)
        rng = np.random.default_rng(0)
        seen = []
        for _ in range(4):
            b = q.select(q.q(phi), rng, 0.0)
            seen.append(b)
            q.update(phi, b, 1.0)  # every behavior earns 1 (α = 1: Q(s, b) becomes 1)
        assert len(set(seen)) == distinct, seen


def test_schedules() -> None:
    assert schedule(0.3, 0.1, "constant", 10, 7) == 0.3
    assert schedule(0.3, 0.1, "linear", 10, 0) == pytest.approx(0.3)
    assert schedule(0.3, 0.1, "linear", 10, 5) == pytest.approx(0.2)
    assert schedule(0.3, 0.1, "linear", 10, 50) == pytest.approx(0.1)
    assert schedule(1.0, 0.0, "exponential", 10, 10) == pytest.approx(0.01)


def test_epsilon_greedy_explores_at_the_rate_asked() -> None:
    q = LinearQ(["bias"], ["x", "y", "z"], _params())
    values = np.array([0.0, 1.0, 0.5])
    rng = np.random.default_rng(1)
    picks = np.array([q.select(values, rng, 0.3) for _ in range(6000)])
    # Greedy 70 % + a third of the 30 % exploration.
    assert abs(np.mean(picks == 1) - 0.8) < 0.02
    assert q.select(values, rng, 0.0) == 1


class _FakeFeatures:
    """Features given in advance, one vector per call."""

    def __init__(self, names, vectors):
        self.names = tuple(names)
        self.vectors = list(vectors)

    def __call__(self, obs):
        return np.asarray(self.vectors.pop(0), dtype=float)


class _FakeBehaviors:
    def __init__(self, names):
        self.names = tuple(names)

    def __len__(self):
        return len(self.names)

    def reset(self, rng):
        pass

    def command(self, b, obs):
        return 0


def _obs(world, index, time_s, pellets_left=True) -> Observation:
    n = world.n_robots
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    return Observation(index, world.robots[index].role, pos[index], np.zeros(2),
                       truth_beliefs(pos, np.zeros((n, 2))),
                       np.full(len(world.arena.pellets_m), pellets_left),
                       np.ones(len(world.arena.power_pellets_m), bool), np.zeros(n), 2.0,
                       time_s)


def _controller(small, vectors, k=2, gamma=0.5):
    params = _params(alpha=1.0, persistence_steps=k, gamma=gamma)
    names = ("f", "bias")
    learner = LinearQ(names, ("x", "y"), params, theta=np.array([[1.0, 0.0], [0.0, 0.5]]))
    nav = NavigationGrid(small.arena)
    ctx = ControllerContext(small, nav, small.pursuer_indices[0])
    c = LearningController(ctx, learner, features=_FakeFeatures(names, vectors),
                           behaviors=_FakeBehaviors(("x", "y")))
    c.reset(np.random.default_rng(0))
    return c, learner


def test_persistence_accumulates_discounted_rewards_into_one_smdp_update(small) -> None:
    phi0, phi2 = [1.0, 1.0], [0.0, 1.0]
    c, q = _controller(small, [phi0, phi2], k=2, gamma=0.5)
    i = c.index
    c.decide(_obs(small, i, 0.0))  # Q(φ0) = [1, 0.5] → x
    assert c.last_decision.behavior == "x" and c.last_decision.td_error is None
    c.feedback(1.0, _obs(small, i, 0.1), False)
    c.decide(_obs(small, i, 0.1))  # held: no new decision, no update
    assert q.updates == 0
    c.feedback(2.0, _obs(small, i, 0.2), False)
    c.decide(_obs(small, i, 0.2))
    # G = 1 + 0.5·2 = 2; γ² max Q(φ2) = 0.25 · max(0, 0.5); δ = 2.125 − Q(φ0, x) = 1.125.
    assert q.updates == 1
    assert c.last_decision.td_error == pytest.approx(1.125)
    np.testing.assert_allclose(q.theta[0], [1.0 + 1.125, 0.0 + 1.125])


@pytest.mark.parametrize("truncated", [False, True])
def test_terminal_does_not_bootstrap_but_truncation_does(small, truncated) -> None:
    phi0, phi_end = [1.0, 1.0], [0.0, 1.0]
    c, q = _controller(small, [phi0, phi_end], k=5, gamma=0.5)
    i = c.index
    c.decide(_obs(small, i, 0.0))  # x, Q = 1
    c.feedback(4.0, _obs(small, i, 0.1), True, truncated=truncated)
    # terminal: δ = 4 − 1 = 3; truncated: δ = 4 + 0.5 · max(0, 0.5) − 1 = 3.25.
    assert c.last_decision.td_error == pytest.approx(3.25 if truncated else 3.0)
    assert q.episodes == 1


def test_truncation_is_inferred_from_the_time_limit(small) -> None:
    c, _ = _controller(small, [[1.0, 1.0], [0.0, 1.0], [1.0, 1.0], [0.0, 1.0]], k=5,
                       gamma=0.5)
    i = c.index
    limit = small.game.time_limit_s
    c.decide(_obs(small, i, limit - 0.1))
    c.feedback(0.2, _obs(small, i, limit), True)  # at the limit, no capture: bootstraps
    assert c.last_decision.td_error == pytest.approx(0.2 + 0.25 - 1.0)
    c.reset(np.random.default_rng(0))
    c.decide(_obs(small, i, limit - 0.1))
    q_before = c.last_decision.q[c.last_decision.behavior]
    capture = -small.game.capture_points
    c.feedback(capture, _obs(small, i, limit), True)  # a capture on the last step: terminal
    assert c.last_decision.td_error == pytest.approx(capture - q_before)
    assert len(c.features.vectors) == 1  # no features computed for a terminal state


def test_the_games_verdict_beats_the_inference(small) -> None:
    """At the time limit a reward as large as a capture's (eating scared pursuers, in a
    world that pays much for them) is not a capture when the game says so: bootstrap."""
    import dataclasses

    c, _ = _controller(small, [[1.0, 1.0], [0.0, 1.0]], k=5, gamma=0.5)
    i = c.index
    limit = small.game.time_limit_s
    c.decide(_obs(small, i, limit - 0.1))
    q_before = c.last_decision.q[c.last_decision.behavior]
    big = -small.game.capture_points
    c.feedback(big, dataclasses.replace(_obs(small, i, limit), terminated=False), True)
    assert c.last_decision.td_error == pytest.approx(big + 0.5 * 0.5 - q_before)  # γ·max Q(φ′)


def test_simulation_observations_carry_the_games_verdict(small) -> None:
    from robopursuit import Simulation

    sim = Simulation(small, seed=3)
    assert sim.observation(0).terminated is False
    rec = sim.record
    while not rec.done:
        rec = sim.step()
    assert sim.observation(0).terminated is rec.game.terminated


def test_inferred_terminal_at_limit_with_capture(small) -> None:
    from robopursuit.learning import _terminal

    i = small.pursuer_indices[0]
    limit = small.game.time_limit_s
    capture = -small.game.capture_points
    assert _terminal(_obs(small, i, 1.0), 0.2, small)  # before the limit: always terminal
    assert not _terminal(_obs(small, i, limit), 0.2, small)
    assert _terminal(_obs(small, i, limit), capture, small)
    assert _terminal(_obs(small, i, limit, pellets_left=False), -500.0, small)
    e = small.evader_index
    assert _terminal(_obs(small, e, limit), -capture, small)
    assert not _terminal(_obs(small, e, limit), 10.0, small)


def test_learning_controllers_learn_in_a_simulation_and_freeze(small) -> None:
    team = LearnerTeam(small, "pursuer")
    nav = NavigationGrid(small.arena)
    sim = Simulation(small, controllers=team.controllers(nav))
    rec = sim.reset(3)
    while not rec.done:
        rec = sim.step()
        for i in team.indices:
            d = rec.decisions[i]
            assert isinstance(d, Decision) and set(d.q) == set(team.behavior_names)
            assert d.behavior in team.behavior_names
    assert team.episodes == 1  # shared by both pursuers, counted once
    assert team.learners[0].updates > 0
    before = team.learners[0].theta.copy()
    frozen = Simulation(small, controllers=team.controllers(nav, learning=False))
    rec = frozen.reset(4)
    while not rec.done:
        rec = frozen.step()
        assert all(rec.decisions[i].epsilon == 0.0 for i in team.indices)
    np.testing.assert_array_equal(team.learners[0].theta, before)


def test_independent_pursuers_have_their_own_weights(small) -> None:
    world = small.with_overrides(learning={"share_pursuers": False})
    team = LearnerTeam(world, "pursuer")
    assert len(team.learners) == len(world.pursuer_indices)
    sim = Simulation(world, controllers=team.controllers(NavigationGrid(world.arena)))
    sim.run_episode(5)
    assert not np.array_equal(team.learners[0].theta, team.learners[1].theta)


def test_weights_round_trip(small, tmp_path) -> None:
    team = LearnerTeam(small, "pursuer")
    team.learners[0].theta = np.random.default_rng(2).normal(size=team.learners[0].theta.shape)
    team.learners[0].episodes = 17
    path = tmp_path / "w.json"
    team.save(path)
    data = json.loads(path.read_text())
    assert data["role"] == "pursuer" and data["world"] == small.name
    assert data["feature_names"][-1] == "bias"
    assert data["hyperparameters"]["gamma"] == small.params["learning"]["gamma"]
    assert "package_version" in data
    back = LearnerTeam.load(path, small, "pursuer")
    np.testing.assert_array_equal(back.learners[0].theta, team.learners[0].theta)
    assert back.episodes == 17


def test_loading_weights_that_do_not_match_is_one_clear_error(small, worlds, tmp_path) -> None:
    team = LearnerTeam(small, "pursuer")
    path = tmp_path / "w.json"
    team.save(path)
    fewer = small.with_overrides(behaviors={"pursuer": ["chase", "patrol"]})
    with pytest.raises(WeightsError, match="behavior names"):
        LearnerTeam.load(path, fewer, "pursuer")
    with pytest.raises(WeightsError, match="world"):
        LearnerTeam.load(path, worlds["classic"], "pursuer")
    with pytest.raises(WeightsError, match="role"):
        LearnerTeam.load(path, small, "evader")
    (tmp_path / "junk.json").write_text("{}")
    with pytest.raises(WeightsError, match="not a robopursuit weights file"):
        LearnerTeam.load(tmp_path / "junk.json", small, "pursuer")


def test_cli_evaluate_exits_2_on_mismatched_weights(tmp_path, robopursuit) -> None:
    run = tmp_path / "run"
    done = robopursuit("train", "small", "--episodes", "1", "--out", str(run), "--no-progress")
    assert done.returncode == 0, done.stderr
    weights = run / "weights_pursuer.json"
    data = json.loads(weights.read_text())
    data["feature_names"][0] = "something_else"
    weights.write_text(json.dumps(data))
    bad = robopursuit("evaluate", str(run), "--episodes", "1", "--no-progress")
    assert bad.returncode == 2
    assert "feature names" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.parametrize(("name", "text", "command", "message"), [
    ("config.json", "not json", "evaluate", "cannot read this run configuration"),
    ("config.json", '{"world": "small"}', "evaluate", "no 'learners'"),
    ("checkpoint.json", "[1, 2", "resume", "cannot read this checkpoint"),
    ("checkpoint.json", '{"episodes_done": "x", "teams": {}}', "resume",
     "not a checkpoint of this run"),
    ("checkpoint.json", '{"episodes_done": 1, "teams": {"pursuer": []}}', "resume",
     "not a robopursuit weights file"),
])
def test_cli_exits_2_on_a_damaged_run_directory(tmp_path, robopursuit, name, text, command,
                                                message) -> None:
    """A run file edited by hand or cut short: one error naming it, no traceback."""
    run = tmp_path / "run"
    train = ["train", "small", "--episodes", "1", "--out", str(run), "--no-progress"]
    done = robopursuit(*train)
    assert done.returncode == 0, done.stderr
    (run / name).write_text(text)
    args = (["evaluate", str(run), "--episodes", "1", "--no-progress"]
            if command == "evaluate" else [*train, "--resume"])
    bad = robopursuit(*args)
    assert bad.returncode == 2, bad.stderr
    assert message in bad.stderr and str(run / name) in bad.stderr
    assert "Traceback" not in bad.stderr


def test_learning_params_come_from_the_world(small) -> None:
    p = LearningParams.from_world(small)
    assert dataclasses.asdict(p) == dict(small.params["learning"])


def test_each_role_starts_from_its_initial_q(small) -> None:
    """Pursuers start optimistic (`pursuer_initial_q`, 500 points by default), the evader
    from θ = 0 (`evader_initial_q`); the online `learning` controller does the same."""
    p = LearningParams.from_world(small)
    assert (p.pursuer_initial_q, p.evader_initial_q) == (500.0, 0.0)
    for role, q0 in (("pursuer", 500.0), ("evader", 0.0)):
        for learner in LearnerTeam(small, role).learners:
            assert learner.theta[:, -1].tolist() == [q0 * p.reward_scale] * len(
                learner.behavior_names)
            assert not learner.theta[:, :-1].any()
    world = small.with_overrides(pursuers={"controller": "learning"})
    sim = Simulation(world, seed=0)
    q = sim.controllers[world.pursuer_indices[0]].learner
    assert q.theta[:, -1].tolist() == [500.0 * p.reward_scale] * len(q.behavior_names)
