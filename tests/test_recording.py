"""Rerun recordings: read back with `rerun.chunk.RrdReader` and checked against the simulation.

No viewer is ever spawned here; the web viewer test serves on local ports only.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from robopursuit import cli
from robopursuit.contract import Controller, ControllerContext, Decision
from robopursuit.controllers import make_controller
from robopursuit.estimation import Beliefs
from robopursuit.recording import Recorder, RecordingError, check_recording, rerun_command
from robopursuit.rendering import robot_colors
from robopursuit.sensors import Status
from robopursuit.simulation import Simulation, StepRecord
from robopursuit.world import World

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

SEEDS = (3, 4)


@pytest.fixture(scope="module", autouse=True)
def strict_rerun():
    """Bad shapes raise instead of warning."""
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(False)


@pytest.fixture(scope="module")
def short(small: World) -> World:
    """The small maze with episodes of at most 12 s (120 steps)."""
    return small.with_overrides(game={"time_limit_s": 12.0})


def record_episodes(world: World, path: Path, seeds=SEEDS, flush_every: int = 50,
                    controllers: dict[int, Controller] | None = None,
                    edit=None) -> list[list[StepRecord]]:
    """Play and record episodes; return every record, per episode."""
    sim = Simulation(world, seed=seeds[0], controllers=controllers)
    episodes = []
    with Recorder.open(world, path, flush_every=flush_every) as recorder:
        for seed in seeds:
            rec = sim.reset(seed)
            recorder.start_episode(seed)
            records = [rec]
            while not rec.done:
                rec = sim.step()
                records.append(rec)
            for r in records:
                recorder.log_step(edit(r) if edit else r)
            episodes.append(records)
    return episodes


class Store:
    """Every temporal row of a recording, per entity, sorted by the `step` timeline."""

    def __init__(self, path: Path) -> None:
        self.reader = RrdReader(str(path))
        self.store = self.reader.store()
        self.paths = set(self.store.schema().entity_paths())
        self.rows: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
        for chunk in self.store.stream().filter(is_static=False).to_chunks():
            batch = chunk.to_record_batch()
            cols = self.rows[chunk.entity_path]
            for name in batch.schema.names:
                column = batch.column(name)
                if pa.types.is_duration(column.type):  # sim_time: as seconds
                    column = pa.compute.divide(column.cast(pa.int64()).cast(pa.float64()), 1e9)
                cols[name].extend(column.to_pylist())
        for cols in self.rows.values():
            order = np.argsort(np.array(cols["step"]), kind="stable")
            for name in list(cols):
                cols[name] = [cols[name][k] for k in order]

    def column(self, entity: str, component: str) -> list:
        return self.rows[entity][component]


@pytest.fixture(scope="module")
def recorded(short: World, tmp_path_factory) -> tuple[Path, list[list[StepRecord]], Store]:
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    episodes = record_episodes(short, path)
    return path, episodes, Store(path)


def test_entity_paths(recorded, short: World) -> None:
    _, _, store = recorded
    names = [r.name for r in short.robots]
    expected = {"/world", "/world/arena/solid", "/world/arena/walls", "/world/pellets",
                "/world/power_pellets", "/metrics/score", "/log/events"}
    for i, a in enumerate(names):
        expected |= {f"/world/robots/{a}", f"/world/robots/{a}/trail",
                     f"/world/rays/{a}/seen", f"/world/rays/{a}/missed",
                     f"/metrics/reward/{a}"}
        expected |= {f"/world/beliefs/{a}/{b}" for j, b in enumerate(names) if i != j}
    assert expected <= store.paths
    assert f"/world/beliefs/{names[0]}/{names[0]}" not in store.paths  # no belief of oneself


def test_steps_episodes_and_times(recorded, short: World) -> None:
    _, episodes, store = recorded
    total = sum(len(ep) for ep in episodes)
    for robot in short.robots:
        path = f"/world/robots/{robot.name}"
        assert store.column(path, "step") == list(range(total))
        counts = np.bincount(store.column(path, "episode"))
        assert counts.tolist() == [len(ep) for ep in episodes]
    times = np.array(store.column("/metrics/score", "sim_time"))
    assert np.all(np.diff(times) > 0)  # episodes follow each other on one time axis
    np.testing.assert_allclose(times, np.arange(total) * short.physics.control_dt_s, atol=1e-6)


def test_positions_beliefs_and_scores_match_the_simulation(recorded, short: World) -> None:
    _, episodes, store = recorded
    records = [r for ep in episodes for r in ep]
    names = [r.name for r in short.robots]
    for i, name in enumerate(names):
        logged = np.array(store.column(f"/world/robots/{name}", "Points2D:positions"))
        np.testing.assert_allclose(logged[:, 0], [r.positions_m[i] for r in records], atol=1e-5)
        rewards = store.column(f"/metrics/reward/{name}", "Scalars:scalars")
        np.testing.assert_allclose(np.ravel(rewards), [r.rewards[i] for r in records])
    scores = np.ravel(store.column("/metrics/score", "Scalars:scalars"))
    np.testing.assert_allclose(scores, [0.0 if r.game is None else r.game.score for r in records])

    obs, tgt = short.evader_index, short.pursuer_indices[0]
    path = f"/world/beliefs/{names[obs]}/{names[tgt]}"
    means = np.array(store.column(path, "Points2D:positions"))[:, 0]
    np.testing.assert_allclose(means, [r.beliefs.mean_m[obs, tgt] for r in records], atol=1e-4)
    strips = store.column(path, "LineStrips2D:strips")
    for k in (0, len(records) // 2, len(records) - 1):
        outline = np.array(strips[k][0])
        mean, cov = records[k].beliefs.mean_m[obs, tgt], records[k].beliefs.cov_m2[obs, tgt]
        np.testing.assert_allclose(outline[0], outline[-1])  # closed
        d = outline - mean
        mahalanobis2 = np.einsum("ki,ij,kj->k", d, np.linalg.inv(cov), d)
        np.testing.assert_allclose(mahalanobis2, 4.0, rtol=2e-3)  # the 2σ ellipse
    # beside the ellipse, the covariance as numbers
    cov = np.array([r.beliefs.cov_m2[obs, tgt] for r in records])
    sx, sy = np.sqrt(cov[:, 0, 0]), np.sqrt(cov[:, 1, 1])
    np.testing.assert_allclose(np.ravel(store.column(path, "sigma_x_m")), sx, rtol=1e-6)
    np.testing.assert_allclose(np.ravel(store.column(path, "sigma_y_m")), sy, rtol=1e-6)
    np.testing.assert_allclose(np.ravel(store.column(path, "rho")), cov[:, 0, 1] / (sx * sy),
                               rtol=1e-5, atol=1e-6)


def test_rays_follow_the_measurements(recorded, short: World) -> None:
    _, episodes, store = recorded
    records = [r for ep in episodes for r in ep]
    name = short.robots[0].name
    seen = store.column(f"/world/rays/{name}/seen", "LineStrips2D:strips")
    missed = store.column(f"/world/rays/{name}/missed", "LineStrips2D:strips")
    why = store.column(f"/world/rays/{name}/missed", "LineStrips2D:class_ids")
    assert any(len(x) for x in missed), "some target is occluded at some step in a maze"
    for k, r in enumerate(records):
        m = r.measurements
        targets = np.flatnonzero(m.seen[0])
        assert len(seen[k]) == len(targets)
        for strip, j in zip(seen[k], targets, strict=True):
            end = r.positions_m[0] + m.range_m[0, j] * np.array([np.cos(m.bearing_rad[0, j]),
                                                                 np.sin(m.bearing_rad[0, j])])
            np.testing.assert_allclose(strip, [r.positions_m[0], end], atol=1e-4)
        missing = np.flatnonzero((m.status[0] != Status.SEEN) & (m.status[0] != Status.SELF))
        assert len(missed[k]) == len(missing)
        assert (why[k] or []) == m.status[0, missing].tolist()
        for strip, j in zip(missed[k], missing, strict=True):  # to where the target truly is
            np.testing.assert_allclose(strip, [r.positions_m[0], r.positions_m[j]], atol=1e-4)


def test_pellets_and_events(recorded, short: World) -> None:
    _, episodes, store = recorded
    pellets = store.column("/world/pellets", "Points2D:positions")
    ep_of_row = store.column("/world/pellets", "episode")
    texts = [t[0] for t in store.column("/log/events", "TextLog:text")]
    total = len(short.arena.pellets_m)
    for e, records in enumerate(episodes):
        rows = [p for p, ep in zip(pellets, ep_of_row, strict=True) if ep == e]
        changes = sum(1 for r in records[1:] if r.game.events.pellets_eaten)
        assert len(rows) == 1 + changes  # the full board, then one row per change
        assert len(rows[0]) == total
        assert len(rows[-1]) == int(records[-1].pellets_left.sum())
        assert f"episode {e} starts (seed {SEEDS[e]})" in texts
        end = [t for t in texts if t.startswith(f"episode {e} ends: ")]
        assert len(end) == 1 and records[-1].game.outcome in end[0]
    eaten = sum(len(r.game.events.pellets_eaten) for ep in episodes for r in ep[1:])
    assert sum(t.startswith("pellet eaten") for t in texts) == eaten


def test_blueprint_is_in_the_file_and_rerun_verifies_it(recorded) -> None:
    path, _, store = recorded
    reader = store.reader
    assert [s.application_id for s in reader.recordings()] == ["robopursuit"]
    assert reader.blueprints() and reader.blueprints()[0].application_id == "robopursuit"
    done = subprocess.run([*rerun_command(), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "verified without error" in done.stdout + done.stderr


class ScriptedLearner(Controller):
    """A stand-in for a learning pursuer: drives like `directional` and reports decisions."""

    BEHAVIORS = ("chase", "intercept")

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.t = 0

    def reset(self, rng: np.random.Generator) -> None:
        self.inner.reset(rng)
        self.t = 0

    def decide(self, obs):
        self.t += 1
        chosen = self.BEHAVIORS[(self.t // 7) % 2]
        self.last_decision = Decision(chosen, {"chase": 0.1 * self.t,
                                               "intercept": -0.05 * self.t},
                                      None if self.t == 1 else 1.0 / self.t, 0.3)
        return self.inner.decide(obs)

    def feedback(self, reward, obs, done) -> None:
        self.inner.feedback(reward, obs, done)


def test_behaviors_q_values_and_td_errors(short: World, tmp_path: Path) -> None:
    sim = Simulation(short)
    learner = ScriptedLearner(make_controller("directional",
                                              ControllerContext(short, sim.navigation, 0)))
    path = tmp_path / "learn.rrd"
    (records,) = record_episodes(short, path, seeds=(5,), controllers={0: learner})
    store = Store(path)
    name = short.robots[0].name
    decided = [r for r in records if r.decisions[0] is not None]
    labels = [x[0] for x in store.column(f"/world/robots/{name}/behavior", "Ellipses2D:labels")]
    assert labels == [r.decisions[0].behavior for r in decided]
    for behavior in ScriptedLearner.BEHAVIORS:
        q = np.ravel(store.column(f"/metrics/q/{name}/{behavior}", "Scalars:scalars"))
        np.testing.assert_allclose(q, [r.decisions[0].q[behavior] for r in decided])
    td = np.ravel(store.column(f"/metrics/td_error/{name}", "Scalars:scalars"))
    np.testing.assert_allclose(td, [r.decisions[0].td_error for r in decided
                                    if r.decisions[0].td_error is not None])
    assert f"/metrics/epsilon/{name}" in store.paths
    # Baseline robots report no decision, so they get no behavior ring.
    assert f"/world/robots/{short.robots[1].name}/behavior" not in store.rows


def test_grid_belief_is_logged_as_a_heat_map(short: World, tmp_path: Path) -> None:
    ny, nx = short.arena.shape
    cell = short.arena.cell_m

    def with_grid(r: StepRecord) -> StepRecord:
        # A one-hot grid belief at each target's true cell.
        n = short.n_robots
        mass = np.zeros((n, n, ny, nx))
        ix = np.clip((r.positions_m[:, 0] / cell).astype(int), 0, nx - 1)
        iy = np.clip((r.positions_m[:, 1] / cell).astype(int), 0, ny - 1)
        mass[:, np.arange(n), iy, ix] = 1.0
        b = r.beliefs
        return dataclasses.replace(r, beliefs=Beliefs(b.mean_m, b.velocity_mps, b.cov_m2,
                                                      mass, cell))

    path = tmp_path / "grid.rrd"
    (records,) = record_episodes(short, path, seeds=(3,), edit=with_grid)
    store = Store(path)
    obs, tgt = short.robots[0].name, short.robots[-1].name
    buffers = store.column(f"/world/beliefs/{obs}/{tgt}/grid", "Image:buffer")
    assert len(buffers) == len(records)
    for k in (0, len(records) - 1):
        img = np.array(buffers[k][0], dtype=np.uint8).reshape(ny, nx, 4)
        pos = records[k].positions_m[-1]
        # Image row 0 is the southern grid row: the peak sits at the target's (iy, ix).
        iy, ix = np.unravel_index(np.argmax(img[..., 3]), (ny, nx))
        assert (ix, iy) == (int(pos[0] / cell), int(pos[1] / cell))


def test_particle_belief_is_logged_as_weighted_points(short: World, tmp_path: Path) -> None:
    n = short.n_robots
    offsets = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.3], [-0.3, 0.0]])

    def with_particles(r: StepRecord) -> StepRecord:
        # Four slots per pair around each target's true position; pair (i, j) keeps the
        # first 1 + (i + j + step) % 3 of them with weight (the rest are padding).
        parts = r.positions_m[None, :, None, :] + offsets[None, None]
        parts = np.broadcast_to(parts, (n, n, 4, 2)).copy()
        kept = 1 + (np.add.outer(np.arange(n), np.arange(n)) + r.step) % 3
        weights = (np.arange(4)[None, None] < kept[..., None]) / kept[..., None]
        b = r.beliefs
        return dataclasses.replace(r, beliefs=Beliefs(
            b.mean_m, b.velocity_mps, b.cov_m2, particles_m=parts, particle_weights=weights))

    path = tmp_path / "particles.rrd"
    # flush_every 7: pairs and steps interleave across several sends.
    (records,) = record_episodes(short, path, seeds=(3,), flush_every=7, edit=with_particles)
    store = Store(path)
    names = [r.name for r in short.robots]
    for i, j in ((0, n - 1), (n - 1, 0), (1, 2)):
        entity = f"/world/beliefs/{names[i]}/{names[j]}/particles"
        positions = store.column(entity, "Points2D:positions")
        weights = store.column(entity, "weight")
        colors = store.column(entity, "Points2D:colors")
        assert len(positions) == len(records)
        for r, pos, w, c in zip(records, positions, weights, colors, strict=True):
            kept = 1 + (i + j + r.step) % 3
            expected = (r.positions_m[j] + offsets[:kept]).astype(np.float32)
            np.testing.assert_array_equal(np.array(pos, dtype=np.float32), expected)
            np.testing.assert_allclose(w, np.full(kept, 1.0 / kept), rtol=1e-6)
            rgba = np.array(c, dtype=np.uint32)
            assert ((rgba >> 8) & 0xFFFFFF == int.from_bytes(
                bytes(robot_colors(short)[j].tolist()), "big")).all()
    subprocess.run([*rerun_command(), "rrd", "verify", str(path)], check=True,
                   capture_output=True)


def test_step_zero_without_start_episode_starts_an_episode(short: World, tmp_path: Path) -> None:
    sim = Simulation(short)
    path = tmp_path / "auto.rrd"
    with Recorder.open(short, path) as recorder:
        for seed in (1, 2):
            rec = sim.reset(seed)
            recorder.log_step(rec)
            for _ in range(5):
                recorder.log_step(rec := sim.step())
    store = Store(path)
    assert store.column("/metrics/score", "episode") == [0] * 6 + [1] * 6
    with pytest.raises(RecordingError):
        recorder.log_step(rec)


# -- command line ------------------------------------------------------------------------


def test_cli_run_records(tmp_path: Path, capsys) -> None:
    path = tmp_path / "cli.rrd"
    code = cli.main(["run", "small", "--episodes", "2", "--seed", "3", "--json",
                     "--record", str(path)])
    out, err = capsys.readouterr()
    assert code == 0
    lines = [json.loads(line) for line in out.splitlines()]  # stdout stays pure JSON
    assert [d["type"] for d in lines] == ["episode", "episode", "summary"]
    assert f"to {path}" in err
    store = Store(path)
    counts = np.bincount(store.column("/world/robots/evader", "episode"))
    assert counts.tolist() == [d["steps"] + 1 for d in lines[:2]]


@pytest.mark.parametrize("bad", ["missing-dir/run.rrd", "run.txt"])
def test_cli_rejects_a_bad_record_path(bad: str, tmp_path: Path, capsys) -> None:
    code = cli.main(["run", "small", "--episodes", "1", "--record", str(tmp_path / bad)])
    assert code == 2
    assert "--record" in capsys.readouterr().err


def test_cli_spawn_without_display_says_so(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = tmp_path / "spawn.rrd"
    code = cli.main(["run", "small", "--episodes", "1", "--spawn", "--record", str(path)])
    err = capsys.readouterr().err
    assert code == 0
    assert "no display" in err and "no viewer opens" in err
    check_recording(path)
    assert cli.main(["run", "small", "--episodes", "1", "--spawn"]) == 0
    assert "nothing is recorded" in capsys.readouterr().err


def _subprocess_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_unrecorded_run_never_imports_rerun() -> None:
    code = ("import sys; from robopursuit import cli; "
            "assert cli.main(['run', 'small', '--episodes', '1']) == 0; "
            "print('rerun' in sys.modules, 'robopursuit.recording' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=_subprocess_env())
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "False False"


def test_ctrl_c_leaves_a_valid_recording(tmp_path: Path) -> None:
    path = tmp_path / "interrupted.rrd"
    proc = subprocess.Popen(
        [sys.executable, "-m", "robopursuit.cli", "run", "small", "--episodes", "1000",
         "--json", "--record", str(path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_subprocess_env())
    try:
        first = json.loads(proc.stdout.readline())  # one episode is done
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    done = subprocess.run([*rerun_command(), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    store = Store(path)
    episodes = np.bincount(store.column("/world/robots/evader", "episode"))
    finished = 1 + sum(1 for line in out.splitlines() if '"episode"' in line)
    assert len(episodes) >= finished
    assert episodes[0] == first["steps"] + 1
    assert store.column("/metrics/score", "step") == list(range(int(episodes.sum())))


def test_view_rejects_missing_and_invalid_files(tmp_path: Path, capsys) -> None:
    assert cli.main(["view", str(tmp_path / "nope.rrd")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.rrd"
    bad.write_text("not a recording\n")
    assert cli.main(["view", str(bad)]) == 2
    assert "not a Rerun recording" in capsys.readouterr().err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_view_without_display_serves_the_web_viewer(recorded) -> None:
    path = recorded[0]
    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "robopursuit.cli", "view", str(path), "--web-port", str(web),
         "--grpc-port", str(grpc)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_subprocess_env())
    try:
        line = proc.stdout.readline()
        assert f"http://127.0.0.1:{web}/?url=" in line, proc.stderr.read()
        url = line.split(": ", 1)[1].strip()
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "no display" in err
    with pytest.raises(OSError):  # the server stopped with the command
        urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=5)


@pytest.mark.skipif(sys.platform != "linux", reason="parent-death signal is Linux-only")
def test_web_viewer_dies_with_a_killed_view_command(recorded) -> None:
    """A `view` killed outright (no chance to clean up) leaves no web viewer serving."""
    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "robopursuit.cli", "view", str(recorded[0]), "--web-port",
         str(web), "--grpc-port", str(grpc)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_subprocess_env())
    try:
        assert f"127.0.0.1:{web}" in proc.stdout.readline()
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        left = subprocess.run(["pgrep", "-f", f"--web-viewer-port {web} "],
                              capture_output=True, text=True).stdout.split()
        if not left:
            break
        time.sleep(0.2)
    assert not left, f"web viewer still running: {left}"


def test_an_env_records_every_control_step_and_the_chosen_behavior(tmp_path: Path) -> None:
    """``record=`` on a gymnasium env: what ``run --record`` writes, for the episodes
    played through the env (every control step, also those a held behavior runs), with
    the behavior the caller chose on the driven robot."""
    import gymnasium as gym

    import robopursuit.envs  # noqa: F401  (registers the gymnasium ids)

    path = tmp_path / "env.rrd"
    env = gym.make("robopursuit/Pursuer-v0", world="small", hold_steps=3, record=str(path))
    env.action_space.seed(0)
    played = []  # (control step of the file, positions, behavior) after each env step
    offset = 0
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            played.append((offset + info["step"], info["positions_m"], info["behavior"]))
            done = terminated or truncated
        offset += info["step"] + 1
    env.close()
    store = Store(path)
    steps = store.column("/world/robots/pursuer_0", "step")
    assert steps == list(range(offset))  # every control step of both episodes, step 0 too
    positions = np.array(store.column("/world/robots/pursuer_0", "Points2D:positions"))[:, 0]
    by_step = dict(zip(store.column("/world/robots/pursuer_0/behavior", "step"),
                       store.column("/world/robots/pursuer_0/behavior", "Ellipses2D:labels"),
                       strict=True))
    for step, truth, behavior in played:
        np.testing.assert_allclose(positions[step], truth[0], atol=1e-5)
        assert by_step[step] == [behavior]
    cli_path = tmp_path / "cli.rrd"
    assert cli.main(["run", "small", "--episodes", "1", "--record", str(cli_path)]) == 0
    assert Store(cli_path).paths - {"/world/robots/pursuer_0/behavior"} <= store.paths


def test_a_parallel_env_records_and_a_copy_does_not(tmp_path: Path) -> None:
    import copy

    from robopursuit.envs import pursuit_v0

    path = tmp_path / "pz.rrd"
    env = pursuit_v0.parallel_env(world="small", hold_steps=2, record=str(path), max_cycles=20)
    env.reset(seed=0)
    twin = copy.deepcopy(env)
    while env.agents:
        env.step({a: 0 for a in env.agents})
        twin.step({a: 0 for a in twin.agents})
    env.close()
    twin.close()
    store = Store(path)
    assert store.column("/world/robots/evader/behavior", "step") == list(range(1, 41))
    assert {label for [label] in store.column("/world/robots/evader/behavior",
                                              "Ellipses2D:labels")} == {"collect"}
