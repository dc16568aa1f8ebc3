"""Worlds that would eat the machine or can never be played as meant are refused when they
are loaded, with one message naming the key to change (the resource budget, reachability,
passage widths, caps)."""

from __future__ import annotations

import numpy as np
import pytest

from robopursuit.world import (
    DEFAULT_TABLE_BUDGET_MB,
    TABLE_BUDGET_ENV,
    WorldError,
    parse_world,
    table_bytes,
)


def open_arena(size_m: float, cell_m: float) -> str:
    return f"""
[arena]
width_m = {size_m}
height_m = {size_m}
cell_m = {cell_m}
pellets = [[{size_m / 2}, {size_m / 2}]]
[pursuers]
starts = [[1.0, 1.0]]
[evader]
start = [{size_m - 1}, {size_m - 1}]
"""


@pytest.mark.parametrize(("size_m", "cell_m"), [(20, 0.1), (1000, 0.1), (1000, 0.0001)])
def test_a_grid_whose_tables_exceed_the_budget_is_refused_before_it_is_built(
        size_m: float, cell_m: float) -> None:
    """20 × 20 m at 0.1 m asked for 10 GiB; 1000 × 1000 m grew to 24 GB before the kernel
    killed it. Now: one message, before any table (or the grid itself) is allocated."""
    with pytest.raises(WorldError, match=rf"cell_m.*more than the budget of 1.0 GiB.*"
                                         rf"coarser cell_m.*{TABLE_BUDGET_ENV}") as info:
        parse_world(open_arena(size_m, cell_m), "big.toml")
    assert info.value.key == "arena.cell_m" and info.value.path == "big.toml"


def test_the_suggested_cell_fits_and_the_budget_is_the_environment_variable(
        monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(WorldError, match=r">= ([0-9.]+) m fits") as info:
        parse_world(open_arena(20, 0.1), "big.toml")
    fits = float(info.value.message.split(">= ")[1].split(" m")[0])
    world = parse_world(open_arena(20, fits), "fits.toml")
    assert table_bytes(int((~world.arena.blocked).sum())) <= DEFAULT_TABLE_BUDGET_MB * 2**20
    monkeypatch.setenv(TABLE_BUDGET_ENV, "1")  # 1 MiB: even `open` is too big
    with pytest.raises(WorldError, match="budget of 1 MiB"):
        parse_world(open_arena(14, 0.5), "open.toml")
    monkeypatch.setenv(TABLE_BUDGET_ENV, "lots")
    with pytest.raises(WorldError, match=rf"{TABLE_BUDGET_ENV}: expected a number of MiB > 0"):
        parse_world(open_arena(14, 0.5), "open.toml")


def test_the_bundled_worlds_stay_far_under_the_budget(worlds) -> None:
    for name, world in worlds.items():
        free = int(np.count_nonzero(~world.arena.blocked))
        assert table_bytes(free) * 10 < DEFAULT_TABLE_BUDGET_MB * 2**20, name
