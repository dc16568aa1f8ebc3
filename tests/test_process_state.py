"""Process-wide state only where it must be: specs and scenario scripts import their
neighbours without editing ``sys.path``, and a user's registration changes nothing for a
world that does not use it (nor the package's own schema)."""

from __future__ import annotations

import itertools
import sys
import textwrap
from pathlib import Path

import pytest

from robopursuit import registry
from robopursuit.registry import Param, load_attr
from robopursuit.registry.base import importable_from
from robopursuit.scenario import load_scenario
from robopursuit.simulation import Simulation
from robopursuit.world import SCHEMA, builtin_schema, load_world, params_to_json

_numbers = itertools.count()


@pytest.fixture
def bare_cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A scratch cwd that is not on ``sys.path`` (as under the ``robopursuit`` console
    script), with ``sys.path`` and ``sys.meta_path`` compared before and after."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    path, meta = list(sys.path), list(sys.meta_path)
    yield tmp_path
    assert sys.path == path and sys.meta_path == meta  # nothing left behind


def fresh(stem: str) -> str:
    """A module name no other test uses."""
    return f"{stem}_{next(_numbers)}"


def write(folder: Path, name: str, source: str) -> None:
    (folder / f"{name}.py").write_text(textwrap.dedent(source), encoding="utf-8")


def test_a_spec_finds_a_module_in_the_cwd_and_its_neighbours(bare_cwd: Path) -> None:
    helper, tactics = fresh("helper"), fresh("tactics")
    write(bare_cwd, helper, "MOVE = 1\n")
    write(bare_cwd, tactics, f"import {helper}\n\ndef north(obs):\n    return {helper}.MOVE\n")
    north = load_attr(f"{tactics}:north")
    assert north(None) == 1
    (bare_cwd / (pkg := fresh("pkg"))).mkdir()
    write(bare_cwd / pkg, "__init__", "")
    write(bare_cwd / pkg, "moves", "def south(obs):\n    return 2\n")
    assert load_attr(f"{pkg}.moves:south")(None) == 2  # a package's submodule too


def test_a_module_in_the_cwd_never_shadows_an_installed_one(bare_cwd: Path) -> None:
    write(bare_cwd, "textwrap", "def dedent(text):\n    return 'shadowed'\n")
    assert load_attr("textwrap:dedent") is textwrap.dedent


def test_a_missing_module_still_says_where_it_is_looked_for(bare_cwd: Path) -> None:
    with pytest.raises(registry.SpecError, match="no module named 'nowhere_at_all'; the "
                                                 "module must be importable"):
        load_attr("nowhere_at_all:f")


def test_a_scenario_imports_modules_next_to_it_without_touching_sys_path(
        bare_cwd: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delitem(sys.modules, "colorsys", raising=False)  # imported afresh here
    folder = bare_cwd / "scenarios"
    folder.mkdir()
    helper = fresh("moves")
    write(folder, helper, "from robopursuit.navigation import Move\n\n"
                          "def stay(obs):\n    return int(Move.STAY)\n")
    # first in the search, as `python s.py` has it: a neighbour shadows an installed module
    write(folder, "colorsys", "SHADOWED = True\n")
    write(folder, "s", f"""
        import colorsys
        from {helper} import stay

        assert colorsys.SHADOWED
        world = "small"
        controllers = {{"pursuer": stay, "evader": "{helper}:stay"}}
        """)
    scenario = load_scenario(folder / "s.py")
    assert scenario.simulation(seed=0).run_episode(seed=0).steps > 0
    del sys.modules["colorsys"]
    import colorsys

    assert not hasattr(colorsys, "SHADOWED")  # only while the script ran


def test_importable_from_takes_its_finder_away_even_on_an_error(tmp_path: Path) -> None:
    meta = list(sys.meta_path)
    with pytest.raises(RuntimeError), importable_from(tmp_path, first=True):
        assert len(sys.meta_path) == len(meta) + 1
        raise RuntimeError
    assert sys.meta_path == meta


WAITER = """
    from robopursuit.navigation import Move

    class Waiter:
        def __init__(self, ctx, patience_s):
            self.patience_s = patience_s

        def decide(self, obs):
            return int(Move.STAY) if obs.time_s < self.patience_s else int(Move.NORTH)
    """


def test_a_registration_changes_nothing_for_worlds_that_do_not_use_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    name = fresh("waiters")
    write(tmp_path, name, WAITER)
    monkeypatch.syspath_prepend(str(tmp_path))
    before = params_to_json(load_world("small").params)
    builtin = {t: dict(k) for t, k in builtin_schema().items()}
    with registry.scoped():
        registry.pursuer_controllers.register(
            "waiter", f"{name}:Waiter",
            params={"patience_s": Param(1.0, "how long it waits", "float", 0.0, 100.0)})
        registry.estimators.register(
            "mine", "robopursuit.estimation.factories:raw_estimator",
            params={"mine_gain": Param(0.5, "a key in the shared [estimation] table")})
        assert "controllers.waiter" in SCHEMA and "mine_gain" in SCHEMA["estimation"]
        # a world of built-ins: the same tables as before the registrations
        assert params_to_json(load_world("small").params) == before
        assert {t: dict(k) for t, k in builtin_schema().items()} == builtin
        assert "waiter" not in builtin_schema()["pursuers"]["controller"].choices
        # a world naming the entries holds their keys, defaults filled in
        waiting = load_world("small").with_overrides(pursuers={"controller": "waiter"},
                                                     estimation={"method": "mine"})
        assert waiting.params["controllers.waiter"] == {"patience_s": 1.0}
        assert waiting.params["estimation"]["mine_gain"] == 0.5
        sim = Simulation(waiting, seed=0)
        assert sim.controllers[0].inner.patience_s == 1.0  # type: ignore[attr-defined]
    # the scope ended: the names are gone, and the schema is the package's own again
    assert "controllers.waiter" not in SCHEMA and "mine_gain" not in SCHEMA["estimation"]
    assert "waiter" not in registry.pursuer_controllers and "mine" not in registry.estimators
    assert {t: dict(k) for t, k in SCHEMA.items()} == builtin
