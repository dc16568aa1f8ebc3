"""World files: bundled worlds, the map alphabet, and one clear error per bad file."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from robopursuit.world import SCHEMA, WorldError, bundled_worlds, load_world, parse_world

GOOD_MAP = '''
[arena]
map = """
%%%%%%
%P..G%
%%%%%%
"""
'''


def test_bundled_worlds_include_the_required_ones(worlds) -> None:
    assert {"classic", "small", "open", "corridors"} <= set(worlds)
    classic = worlds["classic"]
    assert len(classic.pursuer_indices) == 4 and classic.robots[classic.evader_index]
    assert len(classic.arena.power_pellets_m) > 0
    assert any(w.arena.width_m != w.arena.height_m for w in worlds.values())
    assert len(worlds["small"].pursuer_indices) == 2
    assert worlds["open"].arena.wall_boxes_m.shape[0] == 0  # no maze
    assert all(w.description for w in worlds.values())


def test_warren_is_larger_than_classic_and_the_pursuers_start_out_of_sight(worlds) -> None:
    from robopursuit.features import map_tables
    from robopursuit.navigation import NavigationGrid

    warren, classic = worlds["warren"], worlds["classic"]
    assert warren.arena.width_m * warren.arena.height_m > (
        classic.arena.width_m * classic.arena.height_m)
    nav = NavigationGrid(warren.arena)
    assert np.isfinite(nav.distance_m).all()  # one connected maze
    tables = map_tables(warren, nav)
    evader = nav.cell_at(*warren.robots[warren.evader_index].start_m)
    for p in warren.pursuer_indices:
        assert not tables.visible[evader, nav.cell_at(*warren.robots[p].start_m)]
    # A Gaussian prior's mean (the arena's centre) is a corridor, not the pursuers' house.
    centre = nav.cell_at(warren.arena.width_m / 2, warren.arena.height_m / 2)
    house = nav.cell_at(*warren.robots[warren.pursuer_indices[0]].start_m)
    assert nav.distance_m[centre, house] > 5.0


#: What `classic.toml` sets on purpose away from the default (docs/results.md, *How many particles
#: on `classic`*: its small maze needs fewer particles than the default's 128 / 32).
CLASSIC_TUNED = {("estimation", "particle_count"): 40,
                 ("estimation", "particle_count_seen"): 24}


def test_classic_lists_every_schema_key_with_its_default() -> None:
    """The reference world documents every parameter; its values are the defaults, but for
    the few it tunes on purpose (`CLASSIC_TUNED`)."""
    data = tomllib.loads(bundled_worlds()["classic"].read_text())
    for table, params in SCHEMA.items():
        head, _, sub = table.partition(".")
        section = data.get(head, {})
        if sub:
            section = section.get(sub, {})
        for key, param in params.items():
            if key in ("map", "name", "description", "starts", "start"):
                continue  # the world's own content, not a default
            assert key in section, f"classic.toml lacks [{table}] {key}"
            if (table, key) in CLASSIC_TUNED:
                assert section[key] == CLASSIC_TUNED[table, key] != param.default
            else:
                assert section[key] == param.default, f"[{table}] {key} is not the default"


def test_map_rows_read_north_to_south() -> None:
    world = parse_world(GOOD_MAP, "<t>")
    assert world.arena.shape == (3, 6)
    assert world.arena.width_m == 6.0 and world.arena.height_m == 3.0
    evader = world.robots[world.evader_index]
    assert evader.start_m == (1.5, 1.5)
    assert world.robots[0].start_m == (4.5, 1.5)
    np.testing.assert_allclose(world.arena.pellets_m, [[2.5, 1.5], [3.5, 1.5]])
    assert world.arena.blocked[0].all() and world.arena.blocked[2].all()  # south, north rows
    assert not world.arena.blocked[1, 1:5].any()


def test_map_orientation_on_a_non_square_map() -> None:
    text = '''
[arena]
map = """
%%%%%%%
%G....%
%.%%%.%
%P....%
%%%%%%%
"""
'''
    world = parse_world(text, "<t>")
    assert world.robots[0].start_m == (1.5, 3.5)  # G is on the northern corridor
    assert world.robots[world.evader_index].start_m == (1.5, 1.5)
    assert world.arena.blocked[2, 2] and not world.arena.blocked[2, 1]  # iy=2 middle row


def test_overrides_are_validated_like_the_file(small) -> None:
    noisy = small.with_overrides(sensor={"dropout_prob": 0.5})
    assert noisy.sensor.dropout_prob == 0.5 and small.sensor.dropout_prob == 0.05
    with pytest.raises(WorldError, match=r"\[sensor\] dropout_prob"):
        small.with_overrides(sensor={"dropout_prob": 2.0})


def test_substeps_keep_travel_within_a_quarter_radius(worlds) -> None:
    for world in worlds.values():
        travel = max(r.max_speed_mps for r in world.robots) * world.physics.control_dt_s
        assert travel / world.substeps <= 0.25 * min(r.radius_m for r in world.robots) + 1e-12
        assert travel / (world.substeps - 1 or 1) > 0.25 * min(r.radius_m for r in world.robots) \
            or world.substeps == 1  # and no more substeps than that takes


BAD_FILES = [
    ("syntax", "[arena\nmap = 1", r":1:\d+: not valid TOML"),
    ("unknown table", GOOD_MAP + "[sensors]\nrange_sigma_m = 1\n", r"\[sensors\]: unknown table"),
    ("unknown key", GOOD_MAP + "[sensor]\nrange_sigma = 1\n",
     r"\[sensor\] range_sigma: unknown key"),
    ("wrong type", GOOD_MAP + "[sensor]\nocclusion = 'yes'\n",
     r"\[sensor\] occlusion: expected true or false"),
    ("negative radius", GOOD_MAP + "[pursuers]\nradius_m = -0.3\n",
     r"\[pursuers\] radius_m: expected a number in \(0, 10\]"),
    ("zero speed", GOOD_MAP + "[evader]\nmax_speed_mps = 0\n", r"\[evader\] max_speed_mps"),
    ("negative sigma", GOOD_MAP + "[sensor]\nbearing_sigma_rad = -0.1\n",
     r"\[sensor\] bearing_sigma_rad: expected a number in \[0, "),
    ("probability above one", GOOD_MAP + "[sensor]\ndropout_prob = 1.5\n",
     r"\[sensor\] dropout_prob"),
    ("unknown controller", GOOD_MAP + "[pursuers]\ncontroller = 'clever'\n",
     r"\[pursuers\] controller: expected one of"),
    ("no evader start", '[arena]\nmap = """\n%%%%%\n%.G.%\n%%%%%\n"""\n',
     r"\[evader\] start: no evader start"),
    ("two evader starts", '[arena]\nmap = """\n%%%%%%\n%P.GP%\n%%%%%%\n"""\n',
     r"the map has 2"),
    ("tunnel row", '[arena]\nmap = """\n%%%%%%\n P..G \n%%%%%%\n"""\n',
     r"\[arena\] map: row 2 is open at the western border \(' ' in column 1 .*wrap-around "
     r"tunnels are not supported"),
    ("open east end", '[arena]\nmap = """\n%%%%%%\n%P..G.\n%%%%%%\n"""\n',
     r"\[arena\] map: row 2 is open at the eastern border \('\.' in column 6"),
    ("short row", '[arena]\nmap = """\n%%%%%%\n%P.G%\n%%%%%%\n"""\n',
     r"row 2 is open at the eastern border \(the row ends at column 5 of 6"),
    ("open top", '[arena]\nmap = """\n%%.%%%\n%P..G%\n%%%%%%\n"""\n',
     r"row 1 is open at the northern border \('\.' in column 3"),
    ("open bottom", '[arena]\nmap = """\n%%%%%%\n%P..G%\n%%%% %\n"""\n',
     r"row 3 is open at the southern border \(' ' in column 5"),
    ("bad map character", '[arena]\nmap = """\n%%%%%\n%P#G%\n%%%%%\n"""\n',
     r"\[arena\] map: row 2 has \['#'\]"),
    ("overlapping starts", "[arena]\nwidth_m = 5.0\nheight_m = 5.0\npellets = [[1, 1]]\n"
     "[pursuers]\nstarts = [[2.0, 2.0]]\n[evader]\nstart = [2.3, 2.0]\n", r"start overlapping"),
    ("start inside a wall", "[arena]\nwidth_m = 5.0\nheight_m = 5.0\npellets = [[1, 1]]\n"
     "obstacles = [[[2, 2], [3, 2], [3, 3], [2, 3]]]\n"
     "[pursuers]\nstarts = [[2.5, 2.5]]\n[evader]\nstart = [4.0, 4.0]\n",
     r"\[pursuers\] starts: pursuer_0 starts at \(2.5, 2.5\), inside or touching a wall"),
    ("start outside the arena", "[arena]\nwidth_m = 5.0\nheight_m = 5.0\npellets = [[1, 1]]\n"
     "[pursuers]\nstarts = [[7.0, 2.0]]\n[evader]\nstart = [4.0, 4.0]\n", r"inside or touching"),
    ("no pellets", '[arena]\nmap = """\n%%%%%\n%P G%\n%%%%%\n"""\n', r"\[arena\] pellets"),
    ("pellet in a wall", GOOD_MAP + "pellets = [[0.5, 0.5]]\n",
     r"\[arena\] pellets: pellet at \(0.5, 0.5\) lies inside a wall"),
    ("no arena size", "[arena]\npellets = [[1, 1]]\n", r"\[arena\] width_m"),
    ("map and size", GOOD_MAP + "width_m = 4.0\n", r"leave width_m and height_m out"),
    ("more pursuers than starts", GOOD_MAP + "[pursuers]\ncount = 3\n",
     r"\[pursuers\] count: 3 pursuers but only 1 starts"),
    ("non-convex obstacle", "[arena]\nwidth_m = 6.0\nheight_m = 6.0\npellets = [[1, 1]]\n"
     "obstacles = [[[2, 2], [4, 2], [3, 3], [4, 4], [2, 4]]]\n"
     "[pursuers]\nstarts = [[5.0, 5.0]]\n[evader]\nstart = [1.0, 5.0]\n", r"not a convex"),
    ("table is a value", GOOD_MAP + "sensor = 3\n", r"\[arena\] sensor: unknown key"),
    ("not a table", "sensor = 3\n" + GOOD_MAP, r"\[sensor\]: expected a table"),
    ("nan", GOOD_MAP + "[sensor]\nrange_sigma_m = nan\n", r"\[sensor\] range_sigma_m"),
    ("point of wrong length", GOOD_MAP + "pellets = [[1, 2, 3]]\n", r"\[arena\] pellets"),
    ("too few particles", GOOD_MAP + "[estimation]\nparticle_count = 4\n",
     r"\[estimation\] particle_count: expected an integer in \[8, 65536\]"),
    ("no particles in sight", GOOD_MAP + "[estimation]\nparticle_count_seen = 0\n",
     r"\[estimation\] particle_count_seen: expected an integer in \[1, 65536\]"),
    ("unknown particle prior", GOOD_MAP + "[estimation]\nparticle_prior = 'nowhere'\n",
     r"\[estimation\] particle_prior: expected one of 'starts', 'free'"),
]


@pytest.mark.parametrize(("case", "text", "pattern"), BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_world_file_gets_one_clear_error(tmp_path: Path, case: str, text: str,
                                             pattern: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(WorldError, match=pattern) as info:
        load_world(path)
    assert str(path) in str(info.value)


def test_error_names_the_line_of_the_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(GOOD_MAP + "[sensor]\nrange_sigma_m = 0.1\ndropout_prob = -1\n")
    with pytest.raises(WorldError) as info:
        load_world(path)
    assert info.value.line == 10 and f"{path}:10:" in str(info.value)


def test_world_errors_survive_pickling(tmp_path: Path) -> None:
    """Pool and Ray workers send errors back pickled: the message and its parts survive."""
    import pickle

    path = tmp_path / "bad.toml"
    path.write_text(GOOD_MAP + "[sensor]\nrange_sigma_m = 0.1\ndropout_prob = -1\n")
    with pytest.raises(WorldError) as info:
        load_world(path)
    back = pickle.loads(pickle.dumps(info.value))
    assert type(back) is WorldError and str(back) == str(info.value)
    assert (back.path, back.key, back.line) == (info.value.path, "sensor.dropout_prob", 10)


@pytest.mark.parametrize("case", ["unknown key", "no evader start", "syntax"])
def test_cli_exits_2_without_a_traceback(tmp_path: Path, case: str) -> None:
    text = next(t for c, t, _ in BAD_FILES if c == case)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "robopursuit.cli", "run", str(path),
                           "--episodes", "1"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert str(path) in proc.stderr and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1


def test_unreadable_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match="file not found"):
        load_world(tmp_path / "missing.toml")
    with pytest.raises(WorldError, match="no bundled world of that name"):
        load_world("no_such_world")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(WorldError, match="cannot read the file"):
        load_world(binary)
