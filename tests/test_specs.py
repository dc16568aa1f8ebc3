"""``module:attr`` specs wherever a name is accepted: the CLI's options, the env's
``opponents=``, and the three shapes user code may take (class, context factory, plain
function), each error one line naming the spec."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robopursuit.cli import main
from robopursuit.controllers import ControllerContext, make_controller
from robopursuit.navigation import Move, NavigationGrid
from robopursuit.registry import SpecError
from robopursuit.simulation import Simulation
from robopursuit.usercode import CheckedController, FunctionController, takes_context
from robopursuit.world import World, WorldError
from tests.usermodules import write_module

TACTICS = """
    from robopursuit.controllers import ControllerContext
    from robopursuit.navigation import Move


    def north(obs):
        return int(Move.NORTH)


    def seven(obs):
        return 7


    def still(obs):
        return (0.0, float("nan"))


    class Stay:
        def __init__(self, ctx):
            self.index = ctx.index
            self.resets = 0

        def reset(self, rng):
            self.resets += 1

        def decide(self, obs):
            return np.zeros(2)


    def build(ctx: ControllerContext):
        return Stay(ctx)


    def make(context):
        return Stay(context)


    class NoDecide:
        def __init__(self, ctx):
            pass


    NUMBER = 3
    import numpy as np
    """


@pytest.fixture
def tactics(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """The name of a fresh user module holding `TACTICS`, importable from the cwd."""
    monkeypatch.chdir(tmp_path)
    return write_module(tmp_path, monkeypatch, TACTICS)


def context(world: World, index: int) -> ControllerContext:
    return ControllerContext(world, NavigationGrid(world.arena), index)


def test_classes_factories_and_functions_are_told_apart(small: World, tactics: str) -> None:
    evader = small.evader_index
    made = {attr: make_controller(f"{tactics}:{attr}", context(small, evader))
            for attr in ("north", "Stay", "build", "make")}
    assert isinstance(made["north"], FunctionController)
    for attr in ("Stay", "build", "make"):
        assert isinstance(made[attr], CheckedController)
        assert made[attr].inner.index == evader  # type: ignore[attr-defined]
        assert not made[attr].learns  # no feedback method: not a learner
    assert made["north"].decide(None) == int(Move.NORTH)  # type: ignore[arg-type]

    def policy(obs: object) -> int:
        return 0

    def factory(ctx: ControllerContext) -> object:
        return None

    assert not takes_context(policy) and takes_context(factory)
    assert not takes_context(lambda obs: 0) and takes_context(lambda ctx: 0)
    with pytest.raises(SpecError, match=r"class NoDecide has no decide\(obs\) method"):
        make_controller(f"{tactics}:NoDecide", context(small, evader))


def test_a_bad_command_from_user_code_is_one_error_naming_the_spec(small: World,
                                                                   tactics: str) -> None:
    for attr, what in (("seven", "move 7 is not one of the five moves"),
                       ("still", "neither a move")):
        sim = Simulation(small.with_overrides(evader={"controller": f"{tactics}:{attr}"}))
        with pytest.raises(SpecError, match=rf"evader controller '{tactics}:{attr}' returned "
                           rf"a bad command: robot {small.evader_index} \(evader\): .*{what}"):
            sim.step()


def test_run_takes_specs_for_every_role_and_the_estimator(tactics: str,
                                                          capsys: pytest.CaptureFixture
                                                          ) -> None:
    (Path.cwd() / "filters.py").write_text(
        "from robopursuit.estimation import RawEstimator\n\n"
        "def last_seen(world, rng):\n    return RawEstimator(world)\n", encoding="utf-8")
    code = main(["run", "small", "--episodes", "1", "--json", "--pursuers",
                 f"{tactics}:Stay", "--evader", f"{tactics}:north", "--estimator",
                 "filters:last_seen"])
    out = capsys.readouterr()
    assert code == 0, out.err
    episode = json.loads(out.out.splitlines()[0])
    assert episode["outcome"] == "timeout"  # pursuers that stay never catch anyone
    # estimate scores a user's estimator beside a built-in one, on the same measurements
    assert main(["estimate", "small", "--episodes", "1", "--json", "--estimator", "raw",
                 "--estimator", "filters:last_seen"]) == 0
    raw, mine = (json.loads(x) for x in capsys.readouterr().out.splitlines())
    assert mine["estimator"] == "filters:last_seen" and mine["rmse_m"] == raw["rmse_m"]


@pytest.mark.parametrize(("option", "spec", "message"), [
    ("--evader", "nowhere_module:f", "--evader: evader controller 'nowhere_module:f': no "
     "module named 'nowhere_module'; the module must be importable"),
    ("--pursuers", "{t}:missing", "--pursuers: pursuer controller '{t}:missing': module "
     "'{t}' has no attribute 'missing'"),
    ("--pursuers", "{t}:NUMBER", "--pursuers: pursuer controller '{t}:NUMBER': int is not "
     "callable"),
    ("--estimator", "fast", "--estimator: unknown estimator 'fast'; known: grid, particle, "
     "polar, raw, truth, ukf (or a 'module:attr' spec naming your own)"),
    ("--evader", "{t}:seven", "evader controller '{t}:seven' returned a bad command"),
])
def test_spec_errors_are_one_line_with_status_2(tactics: str, option: str, spec: str,
                                                message: str,
                                                capsys: pytest.CaptureFixture) -> None:
    for command in (["run", "small", "--episodes", "1"],
                    ["train", "small", "--episodes", "1", "--out", "run"]):
        if command[0] == "train" and option == "--evader" and "seven" in spec:
            continue  # a bad command shows while playing: run shows it
        code = main([*command, option, spec.format(t=tactics), "--no-progress"]
                    if command[0] == "train" else [*command, option, spec.format(t=tactics)])
        err = capsys.readouterr().err
        assert code == 2
        assert err.count("\n") == 1 and "Traceback" not in err
        assert message.format(t=tactics) in err, err
        assert not Path("run").exists()  # refused before the run directory is made


def test_train_and_evaluate_play_against_a_users_evader(tactics: str,
                                                        capsys: pytest.CaptureFixture
                                                        ) -> None:
    spec = f"{tactics}:north"
    assert main(["train", "small", "--episodes", "2", "--evader", spec, "--out", "run",
                 "--no-progress"]) == 0
    assert json.loads(Path("run/config.json").read_text())["evader"] == spec
    assert main(["evaluate", "run", "--episodes", "1", "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["episodes"] == 1


def test_env_opponents_take_specs(tactics: str) -> None:
    from robopursuit.envs import MotionEnv

    env = MotionEnv(world="small", role="pursuer", opponents={"evader": f"{tactics}:north"})
    env.reset(seed=0)
    assert isinstance(env.sim.controllers[env.sim.world.evader_index], FunctionController)
    env.step(env.action_space.sample())
    with pytest.raises(WorldError, match=r"\[opponents\] evader: evader controller "
                       "'nowhere_module:f': no module named"):
        MotionEnv(world="small", role="pursuer", opponents={"evader": "nowhere_module:f"})


def test_the_same_spec_gives_the_same_episode(small: World, tactics: str) -> None:
    world = small.with_overrides(evader={"controller": f"{tactics}:north"})
    a = Simulation(world).run_episode(seed=5)
    b = Simulation(world).run_episode(seed=5)
    assert a == b and np.isfinite(a.score)


def test_a_sweep_runs_a_users_evader_in_pool_workers(tactics: str,
                                                     capsys: pytest.CaptureFixture) -> None:
    # The pool's workers are other processes: the spec is imported there (they start with
    # this process's sys.path and current directory).
    Path("s.toml").write_text(f'[sweep]\nworld = "small"\nseeds = 1\nevader = '
                              f'"{tactics}:north"\neval_episodes = 1\n\n[grid]\n'
                              '"game.time_limit_s" = [5.0]\n', encoding="utf-8")
    assert main(["sweep", "s.toml", "--out", "out", "--workers", "2", "--no-progress"]) == 0
    summary = json.loads(Path("out/summary.json").read_text())
    assert summary["jobs"] == 1
    Path("bad.toml").write_text('[sweep]\nworld = "small"\nevader = "nowhere_module:f"\n',
                                encoding="utf-8")
    capsys.readouterr()
    assert main(["sweep", "bad.toml", "--out", "bad"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: [sweep] evader: evader controller 'nowhere_module:f': no module" in err
    assert err.count("\n") == 1


def test_an_experiment_against_a_users_evader(tactics: str,
                                              capsys: pytest.CaptureFixture) -> None:
    spec = f"{tactics}:north"
    assert main(["experiment", "phase2", "small", "--seeds", "1", "--episodes", "1",
                 "--eval-episodes", "1", "--workers", "1", "--no-progress", "--out", "x",
                 "--evader", spec, "--set", "game.time_limit_s=5"]) == 0
    request = json.loads(Path("x/experiment.json").read_text())
    assert request["evader"] == spec
    assert {c["evader"] for c in request["configs"]} == {spec}
    capsys.readouterr()
    assert main(["experiment", "phase2", "small", "--pursuers", "random", "--out", "y"]) == 2
    assert ("--pursuers does not apply to phase2: it takes --evader (the fixed side)"
            in capsys.readouterr().err)
    assert not Path("y").exists()


def test_an_env_with_a_spec_opponent_pickles_and_continues_alike(tactics: str) -> None:
    import pickle

    from robopursuit.envs import MotionEnv

    env = MotionEnv(world="small", role="pursuer",
                    opponents={"pursuer": f"{tactics}:Stay", "evader": f"{tactics}:north"})
    env.reset(seed=1)
    env.step(1)
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(5):
        a, b = env.step(3), copy.step(3)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
