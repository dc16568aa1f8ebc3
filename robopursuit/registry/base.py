"""The machinery of the registries: `Param` (one world-file key), `Entry`, `Registry`,
and the resolution of ``module:attr`` specs.

A registry holds the names of one extension kind (a pursuer controller, an evader
behavior, an estimator, ...) and, for each, the code behind it and the world-file keys it
reads (its own part of `world.SCHEMA`). A value that names code is either a registered
name or a ``module:attr`` spec (entry-point syntax: ``my_pkg.tactics:Ambusher``), which is
imported when it is used. Built-in entries name their code by ``module:attr`` strings
too, so this module and the registries import nothing heavy (the world file is checked
without loading numba, pymunk or the estimators).

Standard library only.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.abc
import importlib.machinery
import itertools
import os
import re
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

#: ``module.path:attr.path``, both parts dotted Python identifiers.
SPEC_PATTERN = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*")

# Bumped by every registration, so a cached schema knows when to assemble itself again.
_generation = itertools.count(1)
_current = 0


def generation() -> int:
    """A number that changes whenever an entry or a key is registered anywhere."""
    return _current


def _bump() -> None:
    global _current
    _current = next(_generation)


def is_spec(value: object) -> bool:
    """Whether `value` is written as a ``module:attr`` spec (it may still not import)."""
    return isinstance(value, str) and SPEC_PATTERN.fullmatch(value) is not None


class SpecError(KeyError):
    """A name or ``module:attr`` spec that cannot be used: not registered, not importable,
    not callable, or code that returned a bad command. The message names the spec.

    A `KeyError` (an unknown name was one before specs existed), printed without quotes.
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class UserCodeError(SpecError):
    """User code that was found but failed: built or called with the wrong signature, or
    raised while it ran. Its message names the spec; it is passed on as it is, never
    reported as a bad name in the world file (which other `SpecError` errors of a
    controller being built are)."""


@dataclass(frozen=True)
class Param:
    """One world-file field: its kind, allowed values, default and meaning.

    Attributes:
        registry: for a key that names code (``[pursuers] controller``, ``[estimation]
            method``, ``[behaviors] pursuer``): the `Registry` its names come from; it
            also accepts ``module:attr`` specs. `choices` are then its registered names.
    """

    default: Any
    doc: str
    # float | int | bool | str | choice | names | point | points | segments | polygons
    kind: str = "float"
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # True: value must be > low (not >=)
    choices: tuple[str, ...] = ()
    registry: Registry | None = field(default=None, compare=False, repr=False)

    def expectation(self) -> str:
        """Human text for what a valid value looks like."""
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "names":
            return ("a non-empty list of distinct names from " +
                    ", ".join(repr(c) for c in self.choices))
        text = {"float": "a number", "int": "an integer", "bool": "true or false",
                "str": "a string", "point": "a point [x, y] in metres",
                "points": "a list of points [[x, y], ...] in metres",
                "segments": "a list of segments [[x0, y0, x1, y1], ...] in metres",
                "polygons": "a list of polygons [[[x, y], [x, y], [x, y], ...], ...]"}[self.kind]
        if self.low is not None and self.high is not None:
            lo = "(" if self.low_open else "["
            text += f" in {lo}{self.low:g}, {self.high:g}]"
        elif self.low is not None:
            text += f" {'>' if self.low_open else '>='} {self.low:g}"
        return text


class _FolderFinder(importlib.abc.MetaPathFinder):
    """Finds top-level modules and packages in one folder (a package's submodules are
    found through its own ``__path__``, as always)."""

    def __init__(self, folder: str) -> None:
        self.folder = folder

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if path is not None or "." in name:
            return None
        return importlib.machinery.PathFinder.find_spec(name, [self.folder])


@contextlib.contextmanager
def importable_from(folder: str | os.PathLike[str], first: bool = False) -> Iterator[None]:
    """While the block runs, top-level modules in `folder` can be imported, without
    touching ``sys.path``: a finder for the folder is added to ``sys.meta_path`` and
    taken away after. A module imported then stays in ``sys.modules``.

    Args:
        folder: the directory.
        first: search it before ``sys.path`` (as ``python script.py`` has the script's
            folder: a module there shadows an installed one of the same name), rather
            than after everything else (the current directory, for specs).
    """
    folder = os.path.abspath(folder)
    if not first and ("" in sys.path or folder in sys.path):
        yield  # already importable, and in the order Python has it
        return
    finder = _FolderFinder(folder)
    if first:  # before the path finder, after the built-in and frozen importers
        at = next((k for k, f in enumerate(sys.meta_path)
                   if f is importlib.machinery.PathFinder), len(sys.meta_path))
        sys.meta_path.insert(at, finder)
    else:
        sys.meta_path.append(finder)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(finder)


def load_attr(spec: str, what: str = "spec") -> Any:
    """Import ``module:attr`` and return the attribute.

    The module is imported as Python imports any module, and also found in the current
    directory (as ``python -m`` has it; after everything else, so it never shadows an
    installed module): ``tactics:Ambusher`` finds a ``tactics.py`` (or a ``tactics``
    package) next to where the command runs, and what that module imports next to it
    while it is imported. ``sys.path`` is left as it is: the directory is searched only
    while the spec is imported (`importable_from`).

    Args:
        spec: ``module.path:attr.path``.
        what: what the spec is for, to name it in errors (e.g. ``"evader controller"``).

    Raises:
        SpecError: naming the spec: not of the form, module not found, an exception while
            importing it, or no such attribute.
    """
    if not is_spec(spec):
        raise SpecError(f"{what} {spec!r}: expected a registered name or a 'module:attr' "
                        "spec, e.g. 'my_tactics:Ambusher'")
    module_name, _, attr = spec.partition(":")
    try:
        with importable_from(os.getcwd()):
            obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (module_name == exc.name
                                     or module_name.startswith(exc.name + ".")):
            raise SpecError(
                f"{what} {spec!r}: no module named {exc.name!r}; the module must be "
                f"importable where the command runs: installed, or a {exc.name}.py (or "
                f"package) in the current directory or on PYTHONPATH") from None
        raise SpecError(f"{what} {spec!r}: importing {module_name!r} failed: "
                        f"{type(exc).__name__}: {exc}") from None
    except Exception as exc:  # the user's module raised while importing: say which
        raise SpecError(f"{what} {spec!r}: importing {module_name!r} failed: "
                        f"{type(exc).__name__}: {exc}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise SpecError(f"{what} {spec!r}: module {module_name!r} has no attribute "
                            f"{attr!r}") from None
    return obj


@dataclass(frozen=True)
class Entry:
    """One registered name.

    Attributes:
        name: the name world files and commands use.
        target: the code: a callable, or a ``module:attr`` string imported on first use;
            None for a name the simulation handles itself (the ``truth`` estimator).
        params: the world-file keys this entry reads, in its registry's `params_table`.
        doc: one line about it.
        builtin: the package's own entry (trusted: its commands are not checked).
    """

    name: str
    target: Callable[..., Any] | str | None
    params: Mapping[str, Param]
    doc: str = ""
    builtin: bool = False


@dataclass(frozen=True)
class Family:
    """Names ``PREFIX:ARG`` that a registry accepts besides its entries: one factory for a
    whole family of values (``behavior:flank``, ``behavior:chase``, ...).

    Attributes:
        prefix: the part before the first ``:`` (``"behavior"``).
        target: ``module:attr`` of ``target(ctx, arg) -> object``, imported on first use.
        check: ``arg -> None`` for a usable argument, else the message saying why not
            (what the argument may be).
        doc: one line about the family, ``ARG`` naming the argument.
    """

    prefix: str
    target: str
    check: Callable[[str], str | None]
    doc: str = ""


#: Builds code for a registry from a user's target: ``adapter(target, label, params_table)``
#: → a factory of the registry's kind (e.g. ``ctx -> Controller`` with its commands checked).
Adapter = Callable[[Any, str, "str | None"], Callable[..., Any]]


class Registry:
    """The names of one extension kind, the code behind each, and the keys each reads.

    Args:
        kind: what an entry is, for messages (``"pursuer controller"``, ``"estimator"``).
        table, key: where a world file chooses by name (``[pursuers] controller``).
        selector: the `Param` of that key (its default and doc; kind ``choice`` or
            ``names``); its choices are filled in with the registered names.
        params_table: the world-file table holding an entry's own keys; ``{name}`` is
            replaced by the entry's name (``"controllers.{name}"``).
        adapter: ``module:attr`` of the `Adapter` that wraps user code (None: user
            targets are used as they are).
        keyword_params: an entry's target is called with its keys as keyword arguments
            after the context: ``target(ctx, **world.params[table])`` (controllers).
        class_needs: the methods a user's class must have, as signatures
            (``"decide(obs)"``): a spec naming a class without them is refused by `check`,
            that is with the world file.
    """

    def __init__(self, kind: str, *, table: str, key: str, selector: Param,
                 params_table: str, adapter: str | None = None,
                 keyword_params: bool = False, class_needs: tuple[str, ...] = ()) -> None:
        self.kind, self.table, self.key = kind, table, key
        self.class_needs = class_needs
        self._selector = selector
        self.params_table = params_table
        self._adapter = adapter
        self.keyword_params = keyword_params
        self._entries: dict[str, Entry] = {}
        self._loaded: dict[str, Any] = {}
        self._declared: list[tuple[str, str, Param]] = []  # (entry, key, param) in order
        self._families: dict[str, Family] = {}

    # -- registering -------------------------------------------------------------------

    def register(self, name: str, target: Callable[..., Any] | str, *,
                 params: Mapping[str, Param] | None = None, doc: str = "") -> Entry:
        """Register user code under `name`; world files, commands and envs may then use it.

        Args:
            name: the new name (not a registered one; no ``:``, which marks a spec).
            target: the code, or its ``module:attr`` (imported on first use, so a
                registration costs nothing until a world uses the name).
            params: world-file keys the code reads, ``{key: Param(default, doc, kind,
                low, high)}``; they join `world.SCHEMA` in `params_table`, are validated
                like every key and (with `keyword_params`) passed to the target.
            doc: one line about it.

        Returns:
            The new `Entry`.

        Raises:
            ValueError: a name that is taken or malformed, or a key declared already.
        """
        return self._add(name, target, params or {}, doc, builtin=False)

    def builtin(self, name: str, target: str | None, *,
                params: Mapping[str, Param] | None = None, doc: str = "") -> Entry:
        """Register one of the package's own entries (as `register`; its code is trusted,
        so nothing is wrapped around it)."""
        return self._add(name, target, params or {}, doc, builtin=True)

    def builtin_family(self, prefix: str, target: str, check: Callable[[str], str | None],
                       doc: str = "") -> Family:
        """Accept every value ``PREFIX:ARG`` whose ARG `check` passes, built by
        ``target(ctx, ARG)`` (see `Family`). The package's own: trusted like `builtin`.

        Raises:
            ValueError: a prefix that is taken or not an identifier.
        """
        if not prefix.isidentifier() or prefix in self._families:
            raise ValueError(f"{self.kind} family {prefix!r}: taken or not an identifier")
        family = Family(prefix, target, check, doc)
        self._families[prefix] = family
        _bump()
        return family

    def family_of(self, value: object) -> Family | None:
        """The family a value ``PREFIX:ARG`` belongs to (None for any other value: a
        spec's module is never a family's prefix)."""
        if not isinstance(value, str):
            return None
        prefix, sep, _ = value.partition(":")
        return self._families.get(prefix) if sep else None

    def families(self) -> tuple[Family, ...]:
        """The registered families, in registration order."""
        return tuple(self._families.values())

    def declare(self, params: Mapping[str, Param], owner: str | None = None) -> None:
        """Add world-file keys to `params_table` after those declared so far.

        Args:
            params: the keys.
            owner: the entry that reads them (None: keys several entries share).
        """
        if owner is not None and owner not in self._entries:
            raise ValueError(f"{self.kind} {owner!r} is not registered")
        self._check_keys(params, self.table_of(owner or ""))
        for key, param in params.items():
            self._declared.append((owner or "", key, param))
        if owner is not None:
            e = self._entries[owner]
            self._entries[owner] = Entry(e.name, e.target, {**e.params, **params}, e.doc,
                                         e.builtin)
        _bump()

    def _check_keys(self, params: Mapping[str, Param], table: str) -> None:
        taken = {k for o, k, _ in self._declared if self.table_of(o) == table}
        for key, param in params.items():
            if not isinstance(key, str) or not key.isidentifier():
                raise ValueError(f"{self.kind} key {key!r}: expected a Python identifier")
            if key in taken:
                raise ValueError(f"{self.kind} key {key!r} of [{table}] is declared already")
            if not isinstance(param, Param):
                raise ValueError(f"{self.kind} key {key!r}: expected a world.Param, got "
                                 f"{type(param).__name__}")
            taken.add(key)

    def unregister(self, name: str) -> None:
        """Remove a user's entry and its keys (built-in entries stay).

        Raises:
            ValueError: for a built-in or an unknown name.
        """
        entry = self._entries.get(name)
        if entry is None or entry.builtin:
            raise ValueError(f"{self.kind} {name!r} is not a user's registered entry")
        del self._entries[name]
        self._loaded.pop(name, None)
        self._declared = [d for d in self._declared if d[0] != name]
        _bump()

    def _add(self, name: str, target: Callable[..., Any] | str | None,
             params: Mapping[str, Param], doc: str, builtin: bool) -> Entry:
        if not isinstance(name, str) or not name or ":" in name or name != name.strip():
            raise ValueError(f"{self.kind} name {name!r}: expected a non-empty name "
                             "without ':' (a ':' marks a module:attr spec)")
        if name in self._entries:
            raise ValueError(f"{self.kind} {name!r} is registered already")
        if not builtin and not (callable(target) or is_spec(target)):
            raise ValueError(f"{self.kind} {name!r}: the target must be callable or a "
                             f"'module:attr' string, got {target!r}")
        self._check_keys(params, self.table_of(name))  # all or nothing
        self._entries[name] = Entry(name, target, {}, doc, builtin)
        self.declare(params, owner=name)
        return self._entries[name]

    # -- reading -----------------------------------------------------------------------

    def names(self) -> tuple[str, ...]:
        """Registered names, in registration order."""
        return tuple(self._entries)

    def builtin_names(self) -> tuple[str, ...]:
        """The package's own names, in registration order."""
        return tuple(n for n, e in self._entries.items() if e.builtin)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def entry(self, name: str) -> Entry:
        """The entry of a registered name (`SpecError` for another)."""
        if name not in self._entries:
            raise SpecError(self.unknown(name))
        return self._entries[name]

    def table_of(self, name: str) -> str:
        """The world-file table holding entry `name`'s keys."""
        return self.params_table.format(name=name)

    def selector(self, builtin_only: bool = False) -> Param:
        """The `Param` of ``[table] key``, its choices the registered names (a ``names``
        selector without a default defaults to every built-in name); with
        `builtin_only`, the package's own names only."""
        default = self._selector.default
        if default is None and self._selector.kind == "names":
            default = list(self.builtin_names())
        return Param(default, self._selector.doc, self._selector.kind,
                     choices=self.builtin_names() if builtin_only else self.names(),
                     registry=self)

    def tables(self, builtin_only: bool = False) -> dict[str, dict[str, Param]]:
        """The keys the entries read, ``{table: {key: Param}}``, in declaration order
        (with `builtin_only`, those of the package's own entries and shared keys)."""
        out: dict[str, dict[str, Param]] = {}
        users = self.user_keys() if builtin_only else {}
        for owner, key, param in self._declared:
            if owner not in users:
                out.setdefault(self.table_of(owner), {})[key] = param
        return out

    def user_keys(self) -> dict[str, set[tuple[str, str]]]:
        """The world-file keys of users' entries: entry name → {(table, key)}."""
        out: dict[str, set[tuple[str, str]]] = {}
        for owner, key, _ in self._declared:
            entry = self._entries.get(owner)
            if entry is not None and not entry.builtin:
                out.setdefault(owner, set()).add((self.table_of(owner), key))
        return out

    def snapshot(self) -> Callable[[], None]:
        """A function that puts this registry back as it is now (its entries and keys)."""
        entries, loaded, declared = dict(self._entries), dict(self._loaded), list(self._declared)

        def restore() -> None:
            self._entries, self._loaded, self._declared = (dict(entries), dict(loaded),
                                                           list(declared))
            _bump()
        return restore

    def unknown(self, value: str) -> str:
        """The message for a name that is neither registered nor a spec."""
        families = "".join(f", {f.prefix}:ARG" for f in self._families.values())
        return (f"unknown {self.kind} {value!r}; known: {', '.join(sorted(self._entries))}"
                f"{families} (or a 'module:attr' spec naming your own)")

    # -- resolving ---------------------------------------------------------------------

    def check(self, value: str) -> None:
        """Raise `SpecError` unless `value` is a registered name or a spec that imports
        to something callable (the world file's check; the code is not run)."""
        if value in self._entries:
            return
        family = self.family_of(value)
        if family is not None:
            problem = family.check(value.partition(":")[2])
            if problem is not None:
                raise SpecError(f"{self.kind} {value!r}: {problem}")
            return
        if not is_spec(value):
            raise SpecError(self.unknown(value))
        self.check_target(value, load_attr(value, self.kind))

    def check_target(self, label: str, target: object) -> None:
        """Raise `SpecError` (naming `label`) unless user code `target` is callable and,
        if a class, has the methods `class_needs` lists."""
        if not callable(target):
            raise SpecError(f"{self.kind} {label!r}: {type(target).__name__} is not "
                            "callable; expected a class or a function")
        missing = [m for m in self.class_needs
                   if not callable(getattr(target, m.split("(")[0], None))]
        if isinstance(target, type) and missing:
            raise SpecError(f"{self.kind} {label!r}: class {target.__name__} has no "
                            f"{' or '.join(missing)} method")

    def factory(self, value: str) -> Callable[..., Any]:
        """The factory behind a registered name or a ``module:attr`` spec.

        A built-in entry's target is returned as it is (with `keyword_params`, bound to
        its keys); user code goes through the registry's adapter.

        Raises:
            SpecError: naming the value.
        """
        entry = self._entries.get(value)
        family = self.family_of(value) if entry is None else None
        if family is not None:
            self.check(value)
            return _FamilyFactory(load_attr(family.target, f"{self.kind} {family.prefix!r}"),
                                  value.partition(":")[2])
        if entry is None:
            self.check(value)
            target, table = load_attr(value, self.kind), None
        else:
            if entry.target is None:
                raise SpecError(f"{self.kind} {value!r} is handled by the simulation, "
                                "not built by a factory")
            target = self._load(entry)
            table = self.table_of(value) if self.keyword_params and entry.params else None
        if entry is not None and entry.builtin:
            return target if table is None else _KeywordFactory(target, table)
        if entry is not None:  # registered user code: the rule a spec is checked by
            self.check_target(value, target)
        if self._adapter is None:
            return target if table is None else _KeywordFactory(target, table)
        adapter: Adapter = load_attr(self._adapter, "adapter")
        return adapter(target, value, table)

    def _load(self, entry: Entry) -> Any:
        if entry.name not in self._loaded:
            target = entry.target
            if isinstance(target, str):
                target = load_attr(target, f"{self.kind} {entry.name!r}")
            self._loaded[entry.name] = target
        return self._loaded[entry.name]

    def factories(self) -> FactoryView:
        """A read-only mapping name → factory over this registry (it also accepts specs)."""
        return FactoryView(self)


@dataclass(frozen=True)
class _KeywordFactory:
    """``ctx -> target(ctx, **ctx.world.params[table])``: an entry's keys as keywords."""

    target: Callable[..., Any]
    table: str

    def __call__(self, ctx: Any) -> Any:
        return self.target(ctx, **dict(ctx.world.params.get(self.table, {})))


@dataclass(frozen=True)
class _FamilyFactory:
    """``ctx -> target(ctx, arg)``: one member of a `Family`."""

    target: Callable[..., Any]
    arg: str

    def __call__(self, ctx: Any) -> Any:
        return self.target(ctx, self.arg)


class FactoryView(Mapping[str, Callable[..., Any]]):
    """The factories of a `Registry` as a mapping: iterates the registered names (those
    with code: not ``truth``), and also holds every ``module:attr`` spec, which
    ``view[spec]`` imports."""

    def __init__(self, registry: Registry) -> None:
        self.registry = registry

    def __getitem__(self, value: str) -> Callable[..., Any]:
        return self.registry.factory(value)

    def __contains__(self, value: object) -> bool:
        return (value in self.registry and self.registry.entry(value).target is not None
                ) or is_spec(value) or self.registry.family_of(value) is not None

    def __iter__(self) -> Iterator[str]:
        return (n for n in self.registry.names() if self.registry.entry(n).target is not None)

    def __len__(self) -> int:
        return sum(1 for _ in self)
