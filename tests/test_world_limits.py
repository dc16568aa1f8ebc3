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


WALLED_OFF = '''
[arena]
map = """
%%%%%%%%%
%P..G%..%
%%%%%%%%%
"""
'''


def test_pellets_the_evader_cannot_reach_are_an_error() -> None:
    """A region walled off with pellets in it: the board could never be cleared."""
    with pytest.raises(WorldError, match=r"\[arena\] pellets: pellet at \(6.5, 1.5\) cannot "
                                         r"be reached: walled off.*never be cleared; so are "
                                         r"1 more"):
        parse_world(WALLED_OFF, "walled.toml")


def test_an_open_arena_split_by_a_wall_with_a_gap_narrower_than_the_robots() -> None:
    split = open_arena(10, 0.5).replace("[pursuers]", "walls = [[5, 0, 5, 4.8], [5, 5.2, 5, 10]]"
                                        "\n[pursuers]")
    split = split.replace("pellets = [[5.0, 5.0]]", "pellets = [[2.0, 8.0]]")
    with pytest.raises(WorldError, match=r"pellet at \(2, 8\) cannot be reached.*narrower"):
        parse_world(split, "split.toml")
    wide = split.replace("[5, 0, 5, 4.8], [5, 5.2, 5, 10]", "[5, 0, 5, 3.5], [5, 6.5, 5, 10]")
    assert parse_world(wide, "wide.toml").arena.pellets_m.tolist() == [[2.0, 8.0]]


def test_pursuers_or_power_pellets_walled_off_from_the_evader_are_a_warning() -> None:
    """Playable (the board can be cleared), but maybe not meant: one warning naming them."""
    pen = WALLED_OFF.replace("%P..G%..%", "%P..G%oG%")
    with pytest.warns(UserWarning, match=r"pen.toml:.*\[arena\] power_pellets: power pellet "
                                         r"at \(6.5, 1.5\), pursuer_1 can never reach"):
        world = parse_world(pen, "pen.toml")
    assert len(world.pursuer_indices) == 2


def test_a_robot_as_wide_as_the_mazes_passages_is_an_error() -> None:
    fat = WALLED_OFF.replace("%P..G%..%", "%P..G...%") + "[pursuers]\nradius_m = 0.5\n"
    with pytest.raises(WorldError, match=r"\[pursuers\] radius_m: pursuer_0 is 1 m wide.*"
                                         r"radius_m < 0.5"):
        parse_world(fat, "fat.toml")
    assert parse_world(fat.replace("0.5\n", "0.45\n"), "ok.toml")


def test_more_starts_than_the_pursuer_cap_is_an_error() -> None:
    starts = ", ".join(f"[{1 + (k % 16) * 1.0}, {1 + (k // 16) * 1.0}]" for k in range(65))
    text = open_arena(20, 1.0).replace("starts = [[1.0, 1.0]]", f"starts = [{starts}]")
    text = text.replace("start = [19, 19]", "start = [18.5, 18.5]")
    with pytest.raises(WorldError, match=r"\[pursuers\] starts: 65 pursuer starts, but the "
                                         r"game takes at most 64"):
        parse_world(text, "crowd.toml")
    capped = text.replace("[pursuers]\n", "[pursuers]\ncount = 64\n")
    assert len(parse_world(capped, "capped.toml").pursuer_indices) == 64
