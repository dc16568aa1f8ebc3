"""Generated mazes: every one valid, playable and connected; the same name gives the same
text in every process; names, options and the `maze` command; and `behavior:NAME`
controllers wherever a controller is named."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import warnings
from collections import deque
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from robopursuit import mazes
from robopursuit.world import WorldError, load_world, read_world_text
from tests.conftest import Robopursuit

ROOT = Path(__file__).resolve().parent.parent


def free_component(rows: list[str]) -> tuple[int, int]:
    """(free cells reachable from the evader's start, free cells)."""
    grid = np.array([list(r) for r in rows])
    free = grid != "%"
    start = tuple(np.argwhere(grid == "P")[0])
    seen = {start}
    todo = deque([start])
    while todo:
        y, x = todo.popleft()
        for n in ((y - 1, x), (y + 1, x), (y, x - 1), (y, x + 1)):
            if free[n] and n not in seen:
                seen.add(n)
                todo.append(n)
    return len(seen), int(free.sum())


specs = st.builds(
    mazes.MazeSpec, width=st.integers(12, 32), height=st.integers(7, 32),
    seed=st.integers(0, 2**32), symmetric=st.booleans(), corridor=st.sampled_from([1, 1, 2]),
    braid=st.sampled_from([0.0, 0.5, 1.0]), loops=st.sampled_from([0.0, 0.1, 0.4]),
    power=st.integers(0, 4), pursuers=st.integers(1, 4))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=specs)
# Braiding a dead end of the middle column once opened a wall on its right only.
@example(spec=mazes.MazeSpec(12, 9, 9, braid=0.5, loops=0.0, power=0, pursuers=1))
def test_every_generated_maze_is_a_valid_playable_connected_world(spec: mazes.MazeSpec
                                                                  ) -> None:
    try:
        rows = mazes.maze_rows(spec)
    except mazes.MazeError as exc:
        # Only a lattice or house that does not fit is refused, and only for wide corridors.
        assert spec.corridor > 1 and ("too" in str(exc) or "room for" in str(exc))
        return
    assert len(rows) == spec.height and {len(r) for r in rows} == {spec.width}
    text = "".join(rows)
    assert text.count("P") == 1 and text.count("G") == spec.pursuers
    assert text.count("o") == spec.power
    reached, free = free_component(rows)
    assert reached == free  # one piece: every free cell, the house's too
    if spec.symmetric:
        plain = [r.replace("P", ".").replace("o", ".").replace("G", " ") for r in rows]
        assert plain == [r[::-1] for r in plain]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no WorldWarning either (all reachable)
        world = load_world(spec.name)
    assert world.name == spec.name
    assert len(world.pursuer_indices) == spec.pursuers
    assert len(world.arena.pellets_m) == text.count(".")


@settings(max_examples=25, deadline=None)
@given(size=st.tuples(st.integers(12, 32), st.integers(7, 32)), seed=st.integers(0, 10**6))
def test_no_dead_ends_when_fully_braided(size: tuple[int, int], seed: int) -> None:
    rows = mazes.maze_rows(mazes.MazeSpec(*size, seed))
    grid = np.array([list(r) for r in rows]) != "%"
    ys, xs = np.nonzero(grid)
    exits = (grid[ys - 1, xs].astype(int) + grid[ys + 1, xs] + grid[ys, xs - 1]
             + grid[ys, xs + 1])
    room = np.array([rows[y][x] in " G" for y, x in zip(ys, xs, strict=True)])
    assert (exits[~room] >= 2).all()


def test_the_same_name_gives_the_same_text_in_another_process() -> None:
    names = ["generated:20x11:3", "generated:32x32:7:symmetric=false",
             "generated:17x11:0:corridor=2:braid=0.5"]
    here = [hashlib.sha256(read_world_text(n)[0].encode()).hexdigest() for n in names]
    code = ("import hashlib, sys; from robopursuit.world import read_world_text; "
            "print(' '.join(hashlib.sha256(read_world_text(n)[0].encode()).hexdigest() "
            "for n in sys.argv[1:]))")
    there = subprocess.run([sys.executable, "-c", code, *names], capture_output=True,
                           text=True, check=True, cwd=ROOT,
                           env={"PYTHONPATH": str(ROOT), "PYTHONHASHSEED": "123"})
    assert there.stdout.split() == here


def test_a_maze_is_pinned_bit_for_bit() -> None:
    # The map of one name, fixed: a change of the generator that moves every maze (and
    # every result measured on one) shows here.
    rows = mazes.maze_rows(mazes.parse_maze_name("generated:20x11:3"))
    assert rows == [
        "%%%%%%%%%%%%%%%%%%%%",
        "%o................o%",
        "%.%.%%%%%..%%%%%.%.%",
        "%..................%",
        "%.%%%.%%%  %%%.%%%.%",
        "%...%.% GGGG %.%...%",
        "%.%.%.%%%%%%%%.%.%.%",
        "%.%..............%.%",
        "%.%.%.%.%..%.%.%.%.%",
        "%........P.........%",
        "%%%%%%%%%%%%%%%%%%%%"]


def test_generated_worlds_take_classic_settings_but_the_measured_defaults(worlds) -> None:
    generated = load_world("generated:24x13:4")
    classic = worlds["classic"]
    changed = {(t, k) for t in classic.params for k in classic.params[t]
               if generated.params[t][k] != classic.params[t][k]}
    assert changed == {("world", "name"), ("world", "description"), ("arena", "map"),
                       *mazes.GENERATED_DEFAULTS}
    assert generated.params["estimation"]["method"] == "particle"
    assert "particle" in read_world_text("generated:24x13:4")[0].splitlines()[1]


def test_seeds_and_options_make_different_mazes() -> None:
    base = mazes.maze_rows(mazes.parse_maze_name("generated:24x24:1"))
    assert mazes.maze_rows(mazes.parse_maze_name("generated:24x24:2")) != base
    asym = mazes.maze_rows(mazes.parse_maze_name("generated:24x24:1:symmetric=false"))
    assert asym != [r[::-1] for r in asym]


def test_names_are_canonical_and_families_expand() -> None:
    spec = mazes.parse_maze_name("generated:20x11:3:symmetric=true:loops=0.3")
    assert spec.name == "generated:20x11:3:loops=0.3"  # defaults left out
    family = mazes.parse_maze_family("generated:20x11:1-3,7:symmetric=false")
    assert [s.name for s in family] == [f"generated:20x11:{k}:symmetric=false"
                                        for k in (1, 2, 3, 7)]


@pytest.mark.parametrize("name, says", [
    ("generated:20x11", "expected generated:WIDTHxHEIGHT:SEED"),
    ("generated:20by11:3", "expected WIDTHxHEIGHT"),
    ("generated:20x11:-3", "seed"),
    ("generated:10x11:3", "width"),
    ("generated:20x11:3:lops=1", "unknown maze option 'lops'"),
    ("generated:20x11:3:braid=2", "braid"),
    ("generated:20x11:3:symmetric=maybe", "true or false"),
    ("generated:12x7:3:corridor=3", "room for"),
])
def test_bad_names_are_one_clear_world_error(name: str, says: str) -> None:
    with pytest.raises(WorldError, match=says) as info:
        load_world(name)
    assert str(info.value).startswith(name)


def test_maze_command_writes_the_world_every_command_takes(tmp_path: Path,
                                                           robopursuit: Robopursuit) -> None:
    out = tmp_path / "m.toml"
    proc = robopursuit("maze", "16x9", "--seed", "5", "--out", str(out), "--no-symmetric")
    assert proc.returncode == 0, proc.stderr
    assert out.read_text() == read_world_text("generated:16x9:5:symmetric=false")[0]
    printed = robopursuit("maze", "16x9", "--seed", "5", "--no-symmetric")
    assert printed.stdout == out.read_text()
    from_file = robopursuit("run", str(out), "--episodes", "2", "--json")
    by_name = robopursuit("run", "generated:16x9:5:symmetric=false", "--episodes", "2",
                          "--json")
    assert from_file.returncode == by_name.returncode == 0, by_name.stderr
    assert from_file.stdout == by_name.stdout
    assert robopursuit("maze", "16x9", "--out", str(out)).returncode == 2  # exists


@pytest.mark.parametrize("args", [["9x9"], ["20x11", "--braid", "x"], ["20by11"],
                                  ["20x11", "--power", "9"], ["20x11", "--seed", "-1"]])
def test_maze_command_refuses_bad_arguments_in_one_line(args: list[str],
                                                        robopursuit: Robopursuit) -> None:
    proc = robopursuit("maze", *args)
    assert proc.returncode == 2 and proc.stdout == ""
    assert "Traceback" not in proc.stderr and proc.stderr.strip().splitlines()[-1].startswith(
        "robopursuit maze: error:")


def test_envs_take_a_generated_world() -> None:
    import gymnasium as gym

    import robopursuit.envs  # noqa: F401 - registers the envs
    from robopursuit.envs.pursuit_v0 import parallel_env

    env = gym.make("robopursuit/Pursuer-v0", world="generated:16x9:2")
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    env.close()
    penv = parallel_env(world="generated:16x9:2")
    observations, _ = penv.reset(seed=1)
    assert len(observations) == 5
    penv.close()


# -- behavior:NAME controllers ------------------------------------------------------------


def test_behavior_controllers_run_from_the_command_line(robopursuit: Robopursuit) -> None:
    flank = robopursuit("run", "small", "--pursuers", "behavior:flank", "--evader",
                        "behavior:flee", "--episodes", "2", "--json")
    assert flank.returncode == 0, flank.stderr
    by_set = robopursuit("run", "small", "--set", "pursuers.controller=behavior:flank",
                         "--set", "evader.controller=behavior:flee", "--episodes", "2",
                         "--json")
    assert by_set.stdout == flank.stdout
    uniform = robopursuit("run", "generated:16x9:1", "--pursuers", "behavior:uniform",
                          "--episodes", "1", "--json")
    assert uniform.returncode == 0, uniform.stderr
    assert json.loads(uniform.stdout.splitlines()[-1])["episodes"] == 1


def test_behavior_controllers_play_what_the_experiments_rows_play(small) -> None:
    from robopursuit.experiments.episodes import evaluate_pairing
    from robopursuit.simulation import Simulation

    rows = evaluate_pairing(small, {"pursuer": "behavior:cut-off", "evader": "greedy"}, {},
                            2, 3)
    sim = Simulation(small.with_overrides(pursuers={"controller": "behavior:cut-off"}))
    played = [sim.run_episode(r["seed"]) for r in rows]
    assert [(p.score, p.steps) for p in played] == [(r["score"], r["steps"]) for r in rows]


@pytest.mark.parametrize("args, says", [
    (["--pursuers", "behavior:flee"], "unknown pursuer behavior 'flee'"),
    (["--evader", "behavior:"], "unknown evader behavior ''"),
    (["--set", "pursuers.controller=behavior:nope"], "unknown pursuer behavior 'nope'"),
])
def test_unknown_behaviors_are_refused_in_one_line(args: list[str], says: str,
                                                   robopursuit: Robopursuit) -> None:
    proc = robopursuit("run", "small", "--episodes", "1", *args)
    assert proc.returncode == 2 and says in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_world_file_names_a_behavior_controller(tmp_path: Path,
                                                  robopursuit: Robopursuit) -> None:
    text = (ROOT / "worlds" / "small.toml").read_text()
    path = tmp_path / "w.toml"
    path.write_text(text.replace('controller = "greedy"', 'controller = "behavior:hide"'))
    world = load_world(path)
    assert world.robots[world.evader_index].controller == "behavior:hide"
    assert robopursuit("run", str(path), "--episodes", "1").returncode == 0


# -- experiments over a family of mazes ---------------------------------------------------


def test_families_expand_in_world_lists() -> None:
    from robopursuit.experiments.configs import ExperimentError
    from robopursuit.experiments.families import family_worlds

    assert family_worlds(["generated:16x9:1-2", "small", "generated:16x9:2"]) == [
        "generated:16x9:1", "generated:16x9:2", "small"]
    with pytest.raises(ExperimentError, match="range ends before"):
        family_worlds(["generated:16x9:5-2"])


def test_family_summary_has_cis_over_seeds_and_over_worlds() -> None:
    from robopursuit.experiments.families import summarize_family

    def job(seed: int, scores: dict[str, list[float]]) -> dict:
        return {"seed": seed, "eval": {k: [{"score": v, "captured": 1} for v in vs]
                                       for k, vs in scores.items()}}

    results = [job(0, {"learned": [1.0, 3.0], "learned @ h": [10.0]}),
               job(1, {"learned": [5.0], "learned @ h": [20.0]}),
               job(0, {"learned": [7.0], "learned @ h": [30.0]}),
               job(1, {"learned": [9.0], "learned @ h": [40.0]})]
    s = summarize_family("phase2", ["a", "b"], ["h"], results, ["a", "a", "b", "b"], 1.0)
    seen, held = s["rows"]["learned"]["seen"], s["rows"]["learned"]["held_out"]
    assert seen["world_means"] == {"a": 3.5, "b": 8.0}  # a: seeds 2.0 and 5.0
    assert seen["seed_means"] == {"0": 4.5, "1": 7.0}
    assert seen["score_mean"] == pytest.approx(5.75)
    assert seen["score_ci95_seeds"] > 0 and seen["score_ci95_worlds"] > 0
    # A held-out world's cell pools the jobs of every training world.
    assert held["world_means"] == {"h": 25.0} and held["score_ci95_worlds"] is None
    assert held["seed_means"] == {"0": 20.0, "1": 30.0}


def test_experiment_over_a_family_with_held_out_mazes(tmp_path: Path,
                                                      robopursuit: Robopursuit) -> None:
    out = tmp_path / "fam"
    proc = robopursuit("experiment", "phase1", "--worlds", "generated:16x9:1-2",
                       "--held-out", "generated:16x9:9", "--seeds", "2", "--episodes", "1",
                       "--eval-episodes", "1", "--workers", "1", "--no-progress",
                       "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    learned = summary["rows"]["learned"]
    assert learned["seen"]["worlds"] == 2 and learned["seen"]["seeds"] == 2
    assert learned["held_out"]["worlds"] == 1
    assert summary["rows"]["behavior:flee"]["held_out"]["seeds"] == 2
    assert "95 % CI over worlds" in (out / "results.md").read_text()
    bad = robopursuit("experiment", "phase1", "--worlds", "generated:16x9:1",
                      "--held-out", "generated:16x9:1", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "also a training world" in bad.stderr
    alone = robopursuit("experiment", "phase1", "--held-out", "generated:16x9:1")
    assert alone.returncode == 2 and "--held-out goes with --worlds" in alone.stderr


def test_train_and_evaluate_on_a_generated_world(tmp_path: Path,
                                                 robopursuit: Robopursuit) -> None:
    run = tmp_path / "run"
    trained = robopursuit("train", "generated:16x9:1", "--episodes", "2", "--out", str(run),
                          "--no-progress")
    assert trained.returncode == 0, trained.stderr
    config = json.loads((run / "config.json").read_text())
    assert config["world"] == "generated:16x9:1"
    evaluated = robopursuit("evaluate", str(run), "--episodes", "1", "--no-progress")
    assert evaluated.returncode == 0, evaluated.stderr
    assert json.loads(evaluated.stdout)["estimator"] == "particle"  # the generated default
