"""The house: how the package's modules depend on each other, and what importing it costs.

* no import cycles among robopursuit's modules, function-level (lazy) imports included;
* nothing below the simulation reaches it at run time, counting as edges both imports and
  the ``module:attr`` strings by which the registries name code (their built-ins and the
  adapters that wrap user code), which are imported when used;
* ``import robopursuit``, ``import robopursuit.world`` and ``import robopursuit.contract``
  load none of the heavy libraries (checked in a fresh interpreter's ``sys.modules``;
  nothing is timed);
* rooms meet through public names: no module imports another robopursuit module's
  private (``_x``) name, by ``from … import _x`` or as ``module._x``, beyond an explicit
  allow-list (`PRIVATE_IMPORTS_LEFT`);
* every compiled kernel announces its first compile (`robopursuit.compiling`);
* CI runs exactly the README's test command, then builds the docs strictly.
"""

from __future__ import annotations

import ast
import functools
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "robopursuit"

#: Import cycles that exist today, each as the set of modules of one strongly connected
#: component; a cycle found must lie inside one of these. None since stages 4–6 import
#: the controller contract from `robopursuit.contract` instead of `controllers`.
KNOWN_CYCLES: list[frozenset[str]] = []

#: What ``import robopursuit`` and ``import robopursuit.world`` must not load.
HEAVY = ("gymnasium", "pettingzoo", "pymunk", "numba", "scipy", "rerun")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _type_checking_only(tree: ast.Module) -> set[int]:
    """Nodes inside ``if TYPE_CHECKING:`` blocks (never imported at run time)."""
    inside: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                inside.update(id(n) for n in ast.walk(child))
    return inside


@functools.cache
def imports_of(module: str, type_checking: bool = False) -> frozenset[str]:
    """The robopursuit modules `module` imports anywhere in its code (module level and
    inside functions); ``from pkg import name`` counts as importing ``pkg.name`` when that
    is a module. With `type_checking`, imports only for type checkers count too."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = set() if type_checking else _type_checking_only(tree)
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the module's own package upwards
                package = module.split(".") if path.name == "__init__.py" else \
                    module.split(".")[:-1]
                package = package[:len(package) - node.level + 1]
                base = ".".join([*package, base] if base else package)
            for alias in node.names:
                full = f"{base}.{alias.name}"
                found.add(full if full in MODULES else base)
    return {m for m in found if m in MODULES and m != module}


#: A string naming code in the package by entry-point syntax: ``"robopursuit.x.y:attr"``
#: (or its module part, ``"robopursuit.x.y:"``, that an attribute is appended to).
_SPEC_STRING = re.compile(r"(robopursuit(?:\.[A-Za-z_]\w*)*):(?:[A-Za-z_][\w.]*)?")


@functools.cache
def spec_targets_of(module: str) -> frozenset[str]:
    """The robopursuit modules `module` names in ``module:attr`` strings (what a registry
    imports when one of its entries or its adapter is used)."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    found = {m.group(1) for node in ast.walk(tree)
             if isinstance(node, ast.Constant) and isinstance(node.value, str)
             and (m := _SPEC_STRING.fullmatch(node.value))}
    return frozenset(m for m in found if m in MODULES and m != module)


def reaches(module: str, strings: bool = True) -> set[str]:
    """Every module that running `module` may load: its imports and (with `strings`) the
    modules its ``module:attr`` strings name, and theirs, transitively."""
    seen: set[str] = set()
    todo = [module]
    while todo:
        m = todo.pop()
        for n in imports_of(m) | (spec_targets_of(m) if strings else set()):
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen - {module}


def import_cycles() -> list[frozenset[str]]:
    """The strongly connected components of the import graph with more than one module."""
    graph = {m: imports_of(m) for m in MODULES}
    order: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[frozenset[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        order[v] = low[v] = len(order)
        stack.append(v)
        for w in graph[v]:
            if w not in order:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], order[w])
        if low[v] == order[v]:
            component = set()
            while True:
                w = stack.pop()
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(frozenset(component))

    for module in graph:
        if module not in order:
            visit(module)
    return cycles


def test_the_import_graph_sees_lazy_imports() -> None:
    # The CLI imports the simulation inside its `run` command only: still an edge.
    assert "robopursuit.simulation" in imports_of("robopursuit.cli")
    assert "robopursuit.experiments.configs" in imports_of("robopursuit.experiments.phases")


#: Private names one robopursuit module still takes from another, as ``(importer,
#: "module.name")``: the ones left package-wide (14). Each is a debt, not a licence; a
#: room that gives the name a public home drops its line here.
PRIVATE_IMPORTS_LEFT: frozenset[tuple[str, str]] = frozenset({
    # The batched core runs the per-robot UKF's and the sensors' compiled kernels over a
    # batch of worlds; those kernels have no public interface yet (issue 23, item 5: one
    # UKF path behind the bank's public interface).
    ("robopursuit.batch.kernels", "robopursuit.estimation.ukf._beliefs_kernel"),
    ("robopursuit.batch.kernels", "robopursuit.estimation.ukf._estimator_predict_kernel"),
    ("robopursuit.batch.kernels",
     "robopursuit.estimation.ukf._estimator_update_fallback_kernel"),
    ("robopursuit.batch.kernels", "robopursuit.estimation.ukf._estimator_update_kernel"),
    ("robopursuit.batch.kernels", "robopursuit.sensors._sense_kernel"),
    # The batched physics shares the pymunk physics' constants and force law, so the two
    # stay bit for bit the same model.
    ("robopursuit.physics_batch", "robopursuit.physics._ROBOT_CATEGORY"),
    ("robopursuit.physics_batch", "robopursuit.physics._STATE_FIELDS"),
    ("robopursuit.physics_batch", "robopursuit.physics._WALL_CATEGORY"),
    ("robopursuit.physics_batch", "robopursuit.physics._motor_forces"),
    ("robopursuit.physics_batch", "robopursuit.physics._over_limit"),
})


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_imports_of(module: str, source: str | None = None) -> set[tuple[str, str]]:
    """The private names `module` takes from other robopursuit modules, as ``(module,
    "source.name")``: ``from source import _name`` and ``alias._name`` where ``alias``
    names a robopursuit module (``import robopursuit.x as alias``,
    ``from robopursuit import x``). Type-checking-only imports count too. `source`: the
    module's code (default: its file's)."""
    path = MODULES.get(module, PACKAGE / "not_a_package.py")
    tree = ast.parse(path.read_text(encoding="utf-8") if source is None else source)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found: set[tuple[str, str]] = set()
    aliases: dict[str, str] = {}  # local name -> the robopursuit module it is bound to
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in MODULES and alias.asname:
                    aliases[alias.asname] = alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[:len(package) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            if base not in MODULES:
                continue
            for alias in node.names:
                full = f"{base}.{alias.name}"
                if full in MODULES:
                    aliases[alias.asname or alias.name] = full
                elif _is_private(alias.name):
                    found.add((module, full))
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and _is_private(node.attr)):
            found.add((module, f"{aliases[node.value.id]}.{node.attr}"))
    return {(m, name) for m, name in found if name.rpartition(".")[0] != module}


def test_the_private_import_scan_sees_every_form() -> None:
    code = ("from robopursuit.physics import _motor_forces, Physics\n"
            "from ..experiments.episodes import _world_for\n"
            "from robopursuit import world\n"
            "import robopursuit.sensors as sensing\n"
            "from robopursuit.experiments import _own\n"  # a package's private name
            "world._reachable(sensing._sense_kernel, world.World, _private_here)\n")
    assert private_imports_of("robopursuit.experiments.made_up", code) == {
        ("robopursuit.experiments.made_up", f"robopursuit.{name}") for name in
        ("physics._motor_forces", "experiments.episodes._world_for", "world._reachable",
         "sensors._sense_kernel", "experiments._own")}
    # A module's own private names are its business.
    assert private_imports_of("robopursuit.physics", "from robopursuit.physics import _x") \
        == set()


def test_rooms_meet_through_public_names() -> None:
    found = set().union(*(private_imports_of(m) for m in MODULES))
    new = sorted(found - PRIVATE_IMPORTS_LEFT)
    assert new == [], ("private names imported across modules (give each a public name "
                       f"in the module that owns it): {new}")
    # A name made public, or an import gone, leaves the allow-list too.
    assert sorted(PRIVATE_IMPORTS_LEFT - found) == []
    # What is left: the batched core's reach into the UKF, sensing and physics kernels.
    assert len(PRIVATE_IMPORTS_LEFT) == 10


def test_no_import_cycles_beyond_the_known_ones() -> None:
    new = [sorted(c) for c in import_cycles() if not any(c <= known for known in KNOWN_CYCLES)]
    assert new == [], f"import cycles: {new}"


def test_nothing_in_estimation_imports_the_simulation() -> None:
    below = [m for m in MODULES if m.startswith("robopursuit.estimation")]
    assert below
    offenders = [m for m in below if "robopursuit.simulation" in imports_of(m, True)]
    assert offenders == []


def test_the_registries_strings_are_edges_of_the_graph() -> None:
    # Every module a registry names (its entries' targets, its adapter) is seen as an edge.
    from robopursuit import registry

    named = set()
    for reg in registry.REGISTRIES:
        targets = [reg.entry(n).target for n in reg.builtin_names()] + [reg._adapter]
        named |= {t.partition(":")[0] for t in targets if isinstance(t, str)}
    assert "robopursuit.usercode" in named and "robopursuit.learning" in named
    edges = set().union(*(spec_targets_of(m) for m in MODULES
                          if m.startswith("robopursuit.registry")))
    assert named <= edges


def test_nothing_below_the_simulation_reaches_it_at_run_time() -> None:
    # Below: what the simulation imports. None of it may load the simulation back, by an
    # import or by a registry's string (``estimation.make_estimator("my_mod:make")`` goes
    # through `usercode`, which once imported the simulation for its command check).
    below = reaches("robopursuit.simulation", strings=False)
    assert {"robopursuit.estimation", "robopursuit.registry", "robopursuit.contract"} <= below
    offenders = {m: sorted(reaches(m) & {"robopursuit.simulation"}) for m in sorted(below)}
    assert {m: r for m, r in offenders.items() if r} == {}
    assert "robopursuit.simulation" not in reaches("robopursuit.usercode")


def test_importing_the_package_and_the_world_loads_nothing_heavy() -> None:
    code = ("import json, sys\n"
            f"heavy = {HEAVY!r}\n"
            "def loaded():\n"
            "    return sorted({m.split('.')[0] for m in sys.modules} & set(heavy))\n"
            "import robopursuit\n"
            "after_package = loaded()\n"
            "import robopursuit.world\n"
            "robopursuit.world.load_world('classic')\n"
            "print(json.dumps({'package': after_package, 'world': loaded(),\n"
            "                  'names': sorted(robopursuit.__all__)}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120, cwd=ROOT)
    result = json.loads(out.stdout)
    assert result["package"] == []
    assert result["world"] == []  # loading a bundled world too
    assert {"Simulation", "World", "load_world", "WorldError", "CommandError",
            "EpisodeResult", "StepRecord"} <= set(result["names"])


def test_importing_the_contract_loads_nothing_heavy() -> None:
    # The module a controller author reads first: no numba, scipy or pymunk with it.
    code = ("import json, sys\n"
            "import numpy as np\n"
            "from robopursuit.contract import Beliefs\n"
            "beliefs = Beliefs(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)),\n"
            "                  np.tile(np.eye(2), (2, 2, 1, 1)))\n"
            "assert beliefs.row(0).point_m.shape == (2, 2)  # the types work\n"
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120, cwd=ROOT)
    assert set(json.loads(out.stdout)) & set(HEAVY) == set()


def test_public_names_load_on_first_use() -> None:
    import robopursuit
    from robopursuit.simulation import Simulation

    assert robopursuit.Simulation is Simulation
    assert "Simulation" in dir(robopursuit)
    assert robopursuit.envs.ENV_IDS  # a submodule, imported when first named
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        robopursuit.nothing_here  # noqa: B018


def test_every_kernel_module_takes_njit_from_compiling() -> None:
    # So the first-run notice is installed before any kernel compiles, whichever module
    # a program imports first.
    direct = [m for m, p in MODULES.items() if m != "robopursuit.compiling"
              and re.search(r"^\s*from numba import .*\bnjit\b", p.read_text(), re.M)]
    assert direct == []


#: The rooms of `robopursuit.world` in the order a world file goes through them; each may
#: import (at run time) only the rooms before it, and the package's `__init__` all of them.
WORLD_ROOMS = ("errors", "schema", "spec", "parsing", "validation", "maps", "build")


def test_the_worlds_rooms_import_only_the_rooms_before_them() -> None:
    assert {f"robopursuit.world.{room}" for room in WORLD_ROOMS} == \
        {m for m in MODULES if m.startswith("robopursuit.world.")}
    for i, room in enumerate(WORLD_ROOMS):
        inside = {m.removeprefix("robopursuit.world.")
                  for m in imports_of(f"robopursuit.world.{room}")
                  if m.startswith("robopursuit.world.")}
        assert inside <= set(WORLD_ROOMS[:i]), f"{room} imports {sorted(inside)}"


@pytest.mark.parametrize("seed", range(30))
def test_the_worlds_flood_fill_agrees_with_scipy_labels(seed: int) -> None:
    from scipy import ndimage

    from robopursuit.world.maps import _reachable

    rng = np.random.default_rng(seed)
    free = rng.random((int(rng.integers(1, 25)), int(rng.integers(1, 25)))) < 0.6
    cells = np.argwhere(free)
    if not cells.size:
        return
    iy, ix = cells[rng.integers(len(cells))]
    labels, _ = ndimage.label(free)  # the default structure: 4-connected
    np.testing.assert_array_equal(_reachable(free, int(iy), int(ix)),
                                  labels == labels[iy, ix])


def test_ci_runs_the_readmes_test_command() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    command = re.search(r"Run the lint and the tests.*?```\n(.*?)\n```", readme, re.S)
    assert command is not None
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()
    assert command.group(1).strip() in ci
    assert "ruff check" in command.group(1)
    # ... and then builds the documentation, warnings as errors.
    assert ci.index(command.group(1).strip()) < ci.index("mkdocs build --strict")


def test_the_version_is_pyprojects() -> None:
    import tomllib

    from robopursuit.version import __version__

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert __version__ == pyproject["project"]["version"]
