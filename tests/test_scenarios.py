"""Scenario scripts: ``robopursuit run SCRIPT.py`` plays the world and controllers a
Python file sets; a broken script is one line naming the file, exit status 2."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pytest

from robopursuit.cli import main
from robopursuit.scenario import ScenarioError, load_scenario
from robopursuit.simulation import Simulation
from robopursuit.usercode import CheckedController, FunctionController
from robopursuit.world import load_world

WORLDS = Path(__file__).resolve().parent.parent / "worlds"


@pytest.fixture(autouse=True)
def scratch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run in a scratch folder; what a scenario puts on sys.path is undone after."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    return tmp_path


def script(name: str, *parts: str) -> Path:
    """A script in the cwd: `parts` (each dedented) one after the other."""
    path = Path.cwd() / name
    path.write_text("\n".join(textwrap.dedent(p) for p in parts), encoding="utf-8")
    return path


STAY = """
    from robopursuit.navigation import Move

    def stay(obs):
        return int(Move.STAY)
    """


def test_controllers_by_role_name_and_index_with_the_world_for_the_rest() -> None:
    path = script("s.py", STAY, """
    class North:
        def __init__(self, ctx):
            pass
        def decide(self, obs):
            return int(Move.NORTH)

    world = "small"
    controllers = {"pursuer": stay, "pursuer_1": North}
    """)
    scenario = load_scenario(path)
    assert scenario.world.name == "small" and set(scenario.factories) == {0, 1}
    sim = scenario.simulation(seed=0)
    assert isinstance(sim.controllers[0], FunctionController)
    assert isinstance(sim.controllers[1], CheckedController)
    assert type(sim.controllers[2]).__name__ == "GreedyEvader"  # the world's
    by_index = load_scenario(script("i.py", STAY, 'world = "small"\ncontrollers = {2: stay}'))
    assert set(by_index.factories) == {2}


def test_world_may_be_a_toml_path_beside_the_script_or_a_world() -> None:
    (Path.cwd() / "maps").mkdir()
    (Path.cwd() / "maps" / "w.toml").write_text(
        (WORLDS / "small.toml").read_text(encoding="utf-8").replace('"small"', '"mine"'))
    sub = Path.cwd() / "maps" / "s.py"
    sub.write_text('world = "w.toml"\n', encoding="utf-8")
    assert load_scenario(sub).world.name == "mine"  # relative to the script, not the cwd
    built = script("b.py", """
        from robopursuit.world import load_world
        world = load_world("small").with_overrides(sensor={"dropout_prob": 0.5})
        """)
    assert load_scenario(built).world.sensor.dropout_prob == 0.5


def test_run_plays_a_scenario_like_a_world(capsys: pytest.CaptureFixture) -> None:
    spec_path = script("helpers_for_s.py", STAY)
    del spec_path
    path = script("s.py", 'from helpers_for_s import stay\nworld = "small"\n'
                  'controllers = {"pursuer": stay}\n')
    assert main(["run", str(path), "--episodes", "2", "--seed", "3", "--json",
                 "--set", "game.time_limit_s=5"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [e["seed"] for e in lines[:2]] == [3, 4] and lines[-1]["episodes"] == 2
    assert all(e["outcome"] != "captured" and e["time_s"] <= 5 for e in lines[:2])
    # the same episodes as the world with the same controllers given another way
    world = load_world("small").with_overrides(
        pursuers={"controller": "helpers_for_s:stay"}, game={"time_limit_s": 5.0})
    assert Simulation(world).run_episode(seed=3).score == lines[0]["score"]
    # --pursuers replaces the script's pursuers
    assert main(["run", str(path), "--episodes", "1", "--json", "--pursuers", "directional",
                 "--set", "game.time_limit_s=5"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[0])["score"] != lines[0]["score"]


def test_a_scenario_records(capsys: pytest.CaptureFixture) -> None:
    path = script("s.py", STAY, 'world = "small"\ncontrollers = {"evader": stay}\n')
    assert main(["run", str(path), "--episodes", "1", "--record", "s.rrd",
                 "--set", "game.time_limit_s=2"]) == 0
    assert Path("s.rrd").stat().st_size > 0
    assert "recorded" in capsys.readouterr().err


@pytest.mark.parametrize(("body", "message"), [
    ('controllers = {}\n', "s.py: defines no `world`; a scenario sets `world = ...`"),
    ('x = 1\nworld = 1 / 0\n', "s.py:2: the scenario raised ZeroDivisionError: division by zero"),
    ('world = "small"\nif True\n', "s.py:2: the scenario raised SyntaxError"),
    ('world = 3\n', "s.py: `world` is of type int; expected a bundled world's name"),
    ('world = "no-such-world"\n', "s.py: `world`: no-such-world: no such file and no bundled"),
    ('world = "small"\ncontrollers = ["stay"]\n', "s.py: `controllers` is of type list"),
    ('world = "small"\ncontrollers = {"ghost_9": "random"}\n',
     "s.py: controllers['ghost_9']: world 'small' has no such robot; keys are robot names "
     "(pursuer_0, pursuer_1, evader)"),
    ('world = "small"\ncontrollers = {"evader": "sprinter"}\n',
     "s.py: controllers['evader']: unknown evader controller 'sprinter'"),
    ('world = "small"\ncontrollers = {"evader": "nowhere_mod:f"}\n',
     "s.py: controllers['evader']: evader controller 'nowhere_mod:f': no module named"),
    ('class C:\n    def decide(self, obs):\n        return 0\n'
     'world = "small"\ncontrollers = {"evader": C()}\n',
     "s.py: controllers['evader']: C is a controller instance; give its class"),
    ('world = "small"\ncontrollers = {"evader": 5}\n',
     "s.py: controllers['evader']: controller"),
])
def test_a_broken_scenario_is_one_line_naming_the_file(body: str, message: str,
                                                       capsys: pytest.CaptureFixture) -> None:
    path = script("s.py", body)
    assert main(["run", str(path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"robopursuit run: error: {Path.cwd() / message}" in err, err
    with pytest.raises(ScenarioError):
        load_scenario(path)


def test_a_missing_script_and_other_commands_are_refused(capsys: pytest.CaptureFixture
                                                         ) -> None:
    assert main(["run", "nothing.py"]) == 2
    assert "nothing.py: no such scenario script" in capsys.readouterr().err
    script("s.py", 'world = "small"\n')
    assert main(["calibrate", "s.py", "--episodes", "1"]) == 2
    assert "s.py is a scenario script: scenario scripts run with `robopursuit run" in (
        capsys.readouterr().err)
