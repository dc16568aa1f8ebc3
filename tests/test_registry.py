"""The registries: built-in entries own their world-file keys, user code joins by
`register` or by a ``module:attr`` spec, and `world.SCHEMA` is assembled from them."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from robopursuit import registry
from robopursuit.registry import Param, SpecError
from robopursuit.simulation import Simulation
from robopursuit.world import SCHEMA, WorldError, load_world, parse_world
from tests.usermodules import write_module

PACKAGE = Path(__file__).resolve().parent.parent / "robopursuit"
SMALL = (PACKAGE.parent / "worlds" / "small.toml").read_text(encoding="utf-8")


def small_with(pursuers: str = "directional", evader: str = "greedy", extra: str = "") -> str:
    """worlds/small.toml with other controllers (line 21: pursuers', 24: evader's) and
    `extra` tables at the end."""
    text = SMALL.replace('controller = "directional"', f'controller = "{pursuers}"')
    return text.replace('controller = "greedy"', f'controller = "{evader}"') + extra


def test_the_registry_imports_only_the_standard_library() -> None:
    # world files are checked without numba, pymunk or the estimators: the built-ins are
    # named by module:attr strings, imported when used.
    for path in sorted((PACKAGE / "registry").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                assert (name.startswith("robopursuit.registry") or name == "__future__"
                        or top in sys.stdlib_module_names), f"{path.name} imports {name}"


def test_every_builtin_target_imports_and_is_callable() -> None:
    for reg in registry.REGISTRIES:
        for name in reg.builtin_names():
            entry = reg.entry(name)
            if entry.target is not None:
                assert callable(registry.load_attr(entry.target)), (reg.kind, name)


def test_the_schema_is_assembled_from_the_entries_keys() -> None:
    assert SCHEMA["pursuers"]["controller"].choices == registry.pursuer_controllers.names()
    assert SCHEMA["evader"]["controller"].default == "greedy"
    assert SCHEMA["estimation"]["method"].choices == (
        "truth", "raw", "polar", "ukf", "grid", "particle")
    assert SCHEMA["behaviors"]["pursuer"].default == list(
        registry.pursuer_behaviors.builtin_names())
    for reg in registry.REGISTRIES:
        for name in reg.names():
            for key, param in reg.entry(name).params.items():
                assert SCHEMA[reg.table_of(name)][key] is param
    # each entry owns its keys: the UKF's are the ukf entry's, greed is directional's
    assert set(registry.estimators.entry("ukf").params) == {
        k for k in SCHEMA["estimation"] if k.startswith("ukf_")}
    assert list(registry.pursuer_controllers.entry("directional").params) == ["greed"]
    assert list(SCHEMA) == ["world", "arena", "pursuers", "evader", "sensor", "physics",
                            "game", "estimation", "controllers.directional",
                            "controllers.greedy", "behaviors", "features", "learning"]


def test_names_and_keys_are_refused_twice() -> None:
    reg = registry.pursuer_controllers
    with pytest.raises(ValueError, match="registered already"):
        reg.register("directional", lambda ctx: None)
    with pytest.raises(ValueError, match="without ':'"):
        reg.register("my:thing", lambda ctx: None)
    with pytest.raises(ValueError, match="callable or a 'module:attr'"):
        reg.register("thing", 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="declared already"):
        registry.estimators.register("ukf2", "x:y", params={
            "ukf_alpha": Param(1.0, "again", "float", 0.0, 10.0)})
    assert "ukf2" not in registry.estimators
    with pytest.raises(ValueError, match="not a user's"):
        reg.unregister("directional")


def test_an_unknown_name_names_the_file_table_and_key_and_lists_the_known() -> None:
    with pytest.raises(WorldError) as info:
        parse_world(small_with("sprinter"), "w.toml")
    message = str(info.value)
    assert message.startswith("w.toml:21: [pursuers] controller: expected one of 'random', "
                              "'directional', 'omniscient', 'learning'")
    assert "'sprinter'" in message and "module:attr" in message


def test_a_registered_controller_gets_its_own_table_and_keyword_arguments(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = write_module(tmp_path, monkeypatch, """
        from robopursuit.navigation import Move

        class Waiter:
            def __init__(self, ctx, patience_s):
                self.patience_s = patience_s

            def decide(self, obs):
                return int(Move.STAY) if obs.time_s < self.patience_s else int(Move.NORTH)
        """)
    entry = registry.pursuer_controllers.register(
        "waiter", f"{module}:Waiter", doc="waits, then goes north",
        params={"patience_s": Param(1.0, "how long it waits", "float", 0.0, 100.0)})
    try:
        assert SCHEMA["controllers.waiter"]["patience_s"] is entry.params["patience_s"]
        assert "waiter" in SCHEMA["pursuers"]["controller"].choices
        text = small_with("waiter", extra="\n[controllers.waiter]\npatience_s = 2.5\n")
        world = parse_world(text, "w.toml")
        sim = Simulation(world, seed=0)
        waiter = sim.controllers[world.pursuer_indices[0]]
        assert waiter.inner.patience_s == 2.5  # type: ignore[attr-defined]
        assert sim.run_episode(seed=0).steps > 0
        with pytest.raises(WorldError, match=r"\[controllers.waiter\] patience_s: expected"):
            parse_world(text.replace("2.5", "-1"), "w.toml")
    finally:
        registry.pursuer_controllers.unregister("waiter")
    assert "controllers.waiter" not in SCHEMA
    assert "waiter" not in SCHEMA["pursuers"]["controller"].choices


def test_specs_in_a_world_file_are_imported_when_it_is_checked(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = write_module(tmp_path, monkeypatch, """
        def east(obs):
            return 3
        NUMBER = 7
        """)
    world = parse_world(small_with(evader=f"{module}:east"), "w.toml")
    assert world.robots[world.evader_index].controller == f"{module}:east"
    for spec, why in ((f"{module}:west", "has no attribute 'west'"),
                      (f"{module}:NUMBER", "int is not callable"),
                      ("no_such_module_here:f", "no module named 'no_such_module_here'")):
        with pytest.raises(WorldError, match=r"w.toml:24: \[evader\] controller: ") as info:
            parse_world(small_with(evader=spec), "w.toml")
        assert why in str(info.value) and spec in str(info.value)


def test_a_behavior_spec_joins_a_learners_choices(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    module = write_module(tmp_path, monkeypatch, """
        from robopursuit.behaviors import Chase

        class Charge(Chase):
            \"\"\"chase, under my own name\"\"\"
        """)
    spec = f"{module}:Charge"
    text = small_with("learning", extra=f'\n[behaviors]\npursuer = ["{spec}", "patrol"]\n')
    world = parse_world(text, "w.toml")
    sim = Simulation(world, seed=0)
    assert sim.controllers[0].behaviors.names == (spec, "patrol")  # type: ignore[attr-defined]
    assert sim.run_episode(seed=0).steps > 0
    with pytest.raises(WorldError, match=r"\[behaviors\] pursuer: unknown name 'sprint'"):
        parse_world(text.replace(spec, "sprint"), "w.toml")


USER_BEHAVIORS = """
    import math

    class Keen:
        \"\"\"the lowest-numbered cell: all a behavior needs is costs()\"\"\"

        def __init__(self, ctx):
            pass

        def costs(self, obs, here, options):
            return list(options)

    class Short(Keen):
        def costs(self, obs, here, options):
            return [0.0]

    class NotANumber(Keen):
        def costs(self, obs, here, options):
            return [math.nan] * len(options)

    class Words(Keen):
        def costs(self, obs, here, options):
            return "north"

    class NoCosts:
        def __init__(self, ctx):
            pass
    """


def test_a_user_behavior_needs_only_costs_and_what_it_returns_is_checked(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = write_module(tmp_path, monkeypatch, USER_BEHAVIORS)

    def simulation(name: str) -> Simulation:
        extra = f'\n[behaviors]\npursuer = ["{module}:{name}"]\n'
        return Simulation(parse_world(small_with("learning", extra=extra), "w.toml"), seed=0)

    assert simulation("Keen").run_episode(seed=0).steps > 0  # defaults for the rest
    for name, why in (("Short", r"returned 1 costs for \d option cells"),
                      ("NotANumber", "returned NaN"),
                      ("Words", "returned str; expected a list of")):
        with pytest.raises(SpecError, match=rf"behavior '{module}:{name}': costs\(\) {why}"):
            simulation(name).run_episode(seed=0)
    with pytest.raises(WorldError, match=r"w.toml:\d+: \[behaviors\] pursuer: .*class NoCosts "
                       "has no costs\\(obs, here, options\\) method"):
        simulation("NoCosts")


def test_a_bad_user_behavior_is_one_line_and_status_2(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    from robopursuit.cli import main

    module = write_module(tmp_path, monkeypatch, USER_BEHAVIORS)
    world = tmp_path / "w.toml"
    world.write_text(small_with("learning",
                                extra=f'\n[behaviors]\npursuer = ["{module}:Short"]\n'))
    assert main(["run", str(world), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"behavior '{module}:Short': costs() returned 1 costs" in err


def test_an_estimator_spec_is_built_and_checked(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    module = write_module(tmp_path, monkeypatch, """
        from robopursuit.estimation import RawEstimator

        def mine(world, rng):
            return RawEstimator(world)

        def broken(world, rng):
            return object()
        """)
    world = load_world("small").with_overrides(estimation={"method": f"{module}:mine"})
    raw = load_world("small").with_overrides(estimation={"method": "raw"})
    assert (Simulation(world, seed=3).run_episode(seed=3)
            == Simulation(raw, seed=3).run_episode(seed=3))
    bad = load_world("small").with_overrides(estimation={"method": f"{module}:broken"})
    with pytest.raises(WorldError, match="built a object without reset"):
        Simulation(bad, seed=0)


def test_factory_views_hold_names_and_specs() -> None:
    from robopursuit.controllers import PURSUER_FACTORIES
    from robopursuit.estimation import ESTIMATOR_FACTORIES

    assert list(PURSUER_FACTORIES) == ["random", "directional", "omniscient", "learning"]
    assert "truth" not in ESTIMATOR_FACTORIES and "truth" not in list(ESTIMATOR_FACTORIES)
    assert "some_module:thing" in PURSUER_FACTORIES and "sprinter" not in PURSUER_FACTORIES
    with pytest.raises(SpecError, match="unknown pursuer controller 'sprinter'"):
        PURSUER_FACTORIES["sprinter"]


def test_the_world_file_reference_is_what_it_was_before_the_registries() -> None:
    # `robopursuit worlds --schema` as main printed it when the keys still lived in
    # world.py. A deliberate change of a key updates the file: `robopursuit worlds
    # --schema > tests/golden/schema.md`.
    from robopursuit.cli import schema_markdown

    golden = Path(__file__).resolve().parent / "golden" / "schema.md"
    assert schema_markdown() + "\n" == golden.read_text(encoding="utf-8")
