"""Frames for gymnasium's rgb_array mode: shape, and things drawn where they are.

The corridors world is 26 × 7 m, so a frame swapped in x and y has the wrong shape and
puts robots at the wrong pixels.
"""

from __future__ import annotations

import dataclasses
import os
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robopursuit.estimation import Beliefs
from robopursuit.rendering import (
    BACKGROUND_RGB,
    PELLET_RGB,
    SCARED_RGB,
    WALL_FILL_RGB,
    HumanRenderer,
    NoDisplayWarning,
    PixelMap,
    ellipse_points,
    render_frame,
    robot_colors,
)
from robopursuit.simulation import Simulation, StepRecord
from robopursuit.world import World


@pytest.fixture(scope="module")
def corridors(worlds: dict[str, World]) -> World:
    return worlds["corridors"]


@pytest.fixture(scope="module")
def start(corridors: World) -> StepRecord:
    return Simulation(corridors, seed=1).reset(1)


def _pixel(frame: np.ndarray, pixels: PixelMap, point_m) -> tuple[int, int, int]:
    col, row = np.floor(pixels.to_pixels(np.asarray(point_m, dtype=float))).astype(int)
    return tuple(int(v) for v in frame[row, col])


def test_shape_and_dtype_follow_the_arena(corridors: World, start: StepRecord) -> None:
    frame = render_frame(corridors, start, size=520)
    assert frame.shape == (140, 520, 3)  # 26 × 7 m: wide, not tall
    assert frame.dtype == np.uint8
    boxed = render_frame(corridors, start, size=(300, 200))
    assert boxed.shape == (200, 300, 3)
    assert render_frame(corridors, None, size=104).shape == (28, 104, 3)


def test_robots_walls_and_pellets_are_where_the_world_puts_them(corridors: World,
                                                                start: StepRecord) -> None:
    frame = render_frame(corridors, start, size=780)
    pixels = PixelMap.fit(corridors, 780)
    colors = robot_colors(corridors)
    for i, position in enumerate(start.positions_m):
        assert _pixel(frame, pixels, position) == tuple(colors[i])
        # The same spot with x and y swapped (where it is inside the frame) is not the robot.
        swapped = position[::-1]
        if swapped[0] < corridors.arena.width_m and swapped[1] < corridors.arena.height_m:
            assert _pixel(frame, pixels, swapped) != tuple(colors[i])
    x0, y0, x1, y1 = corridors.arena.wall_boxes_m[0]
    assert _pixel(frame, pixels, [(x0 + x1) / 2, (y0 + y1) / 2]) == WALL_FILL_RGB
    # The north-west corner cell (1, 5) of the map holds a power pellet, (2, 5) a pellet.
    pellet = corridors.arena.pellets_m[0]
    assert _pixel(frame, pixels, pellet) == PELLET_RGB
    eaten = dataclasses.replace(start, pellets_left=np.zeros_like(start.pellets_left))
    assert _pixel(render_frame(corridors, eaten, size=780), pixels, pellet) == BACKGROUND_RGB


def test_scared_pursuers_are_blue(corridors: World, start: StepRecord) -> None:
    p = corridors.pursuer_indices[0]
    scared = start.scared_s.copy()
    scared[p] = 3.0
    frame = render_frame(corridors, dataclasses.replace(start, scared_s=scared), size=520)
    assert _pixel(frame, PixelMap.fit(corridors, 520), start.positions_m[p]) == SCARED_RGB


def test_beliefs_of_one_observer_are_drawn_as_2_sigma_ellipses(corridors: World,
                                                               start: StepRecord) -> None:
    n = corridors.n_robots
    observer, target = corridors.evader_index, corridors.pursuer_indices[0]
    mean = np.broadcast_to(np.array([6.5, 3.5]), (n, n, 2)).copy()
    cov = np.broadcast_to(np.diag([1.0, 0.25]), (n, n, 2, 2)).copy()  # σx = 1, σy = 0.5
    others = [j for j in range(n) if j not in (observer, target)]
    mean[observer, others] = [20.0, 1.5]  # keep the other ellipses out of the way
    beliefs = Beliefs(mean, np.zeros((n, n, 2)), cov)
    record = dataclasses.replace(start, beliefs=beliefs)
    size = 1040
    pixels = PixelMap.fit(corridors, size)
    plain = render_frame(corridors, record, size=size)
    frame = render_frame(corridors, record, size=size, beliefs_of=observer)
    rgb = robot_colors(corridors)[target]
    for point in ([6.5 + 2.0, 3.5], [6.5, 3.5 + 1.0], [6.5 - 2.0, 3.5]):  # on the 2σ outline
        col, row = np.floor(pixels.to_pixels(np.array(point))).astype(int)
        window = frame[row - 2:row + 3, col - 2:col + 3].reshape(-1, 3)
        assert (window == rgb).all(axis=1).any(), point
    assert not np.array_equal(plain, frame)
    with pytest.raises(ValueError, match="beliefs_of"):
        render_frame(corridors, record, size=size, beliefs_of=n)


def test_grid_belief_is_drawn_as_a_heat_map(corridors: World, start: StepRecord) -> None:
    n = corridors.n_robots
    ny, nx = corridors.arena.shape
    mass = np.zeros((n, n, ny, nx))
    mass[..., 3, 20] = 1.0  # every belief: the free cell (20, 3)
    b = start.beliefs
    record = dataclasses.replace(start, beliefs=Beliefs(b.mean_m, b.velocity_mps, b.cov_m2,
                                                        mass, corridors.arena.cell_m))
    pixels = PixelMap.fit(corridors, 520)
    centre = [20.5, 3.75]  # inside the cell, away from its pellet
    before = _pixel(render_frame(corridors, record, size=520), pixels, centre)
    after = _pixel(render_frame(corridors, record, size=520, beliefs_of=0), pixels, centre)
    assert before == BACKGROUND_RGB
    assert after != before and after[0] > after[2]  # tinted orange


def test_particle_belief_is_drawn_as_dots_by_weight(corridors: World,
                                                     start: StepRecord) -> None:
    n = corridors.n_robots
    observer, target = 0, corridors.evader_index
    parts = np.broadcast_to(np.array([1.5, 1.5]), (n, n, 4, 2)).copy()  # out of the way
    weights = np.zeros((n, n, 4))
    weights[..., 0] = 1.0
    # Observer 0's belief of the evader: two particles with weight and one slot of padding
    # (weight 0, which must not be drawn), in three free cells away from the pellets.
    parts[observer, target, :3] = [[20.5, 3.75], [10.5, 3.75], [14.5, 3.75]]
    weights[observer, target] = [0.75, 0.25, 0.0, 0.0]
    b = start.beliefs
    record = dataclasses.replace(start, beliefs=Beliefs(
        b.mean_m, b.velocity_mps, b.cov_m2, particles_m=parts, particle_weights=weights))
    size = 1040
    pixels = PixelMap.fit(corridors, size)
    plain = render_frame(corridors, record, size=size)
    frame = render_frame(corridors, record, size=size, beliefs_of=observer)
    rgb = np.array(robot_colors(corridors)[target], dtype=float)
    heavy, light, padding = (np.array(_pixel(frame, pixels, p), dtype=float)
                             for p in parts[observer, target, :3])
    assert _pixel(plain, pixels, parts[observer, target, 0]) == BACKGROUND_RGB
    assert padding.tolist() == list(BACKGROUND_RGB)
    # Blended towards the target's colour, the heavier particle more opaquely.
    background = np.array(BACKGROUND_RGB, dtype=float)
    share = [float(np.dot(p - background, rgb - background) / np.dot(rgb - background,
                                                                      rgb - background))
             for p in (heavy, light)]
    assert share[0] > share[1] > 0.1


@settings(max_examples=50, deadline=None)
@given(st.floats(0.05, 5.0), st.floats(0.05, 5.0), st.floats(-0.95, 0.95),
       st.floats(-10, 10), st.floats(-10, 10))
def test_ellipse_points_lie_on_the_n_sigma_contour(sx: float, sy: float, rho: float,
                                                   mx: float, my: float) -> None:
    cov = np.array([[sx * sx, rho * sx * sy], [rho * sx * sy, sy * sy]])
    mean = np.array([mx, my])
    pts = ellipse_points(mean, cov, n_sigma=2.0, n=40)
    assert pts.shape == (41, 2)
    np.testing.assert_array_equal(pts[0], pts[-1])
    d = pts - mean
    np.testing.assert_allclose(np.einsum("ki,ij,kj->k", d, np.linalg.inv(cov), d), 4.0,
                               rtol=1e-6)


def test_human_renderer_without_display_warns_and_keeps_working(
        corridors: World, start: StepRecord, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    with pytest.warns(NoDisplayWarning, match="no display"):
        window = HumanRenderer(corridors, size=260, fps=1000)
    assert not window.visible and window.driver == "dummy"
    assert "SDL_VIDEODRIVER" not in os.environ  # forced for SDL only, not left behind
    window.render(start, beliefs_of=0)
    window.close()
    window.render(start)  # closed: a no-op
    assert window.closed


def test_human_renderer_with_an_unreachable_display_warns(corridors: World, start: StepRecord,
                                                          monkeypatch) -> None:
    monkeypatch.setenv("DISPLAY", ":987")  # no X server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    with pytest.warns(NoDisplayWarning, match="shows nothing"):
        window = HumanRenderer(corridors, size=200)
    assert not window.visible
    window.render(start)
    window.close()


def test_human_window_shows_the_rgb_frame(corridors: World, start: StepRecord) -> None:
    # The window path (display init, blit, flip, events) on SDL's dummy driver, which
    # the test asks for (conftest): no warning, and the window holds the very frame.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        window = HumanRenderer(corridors, size=260, fps=1000)
        other = HumanRenderer(corridors, size=180)  # one display per process: shared
    window.render(start, beliefs_of=1)
    np.testing.assert_array_equal(window.frame(),
                                  render_frame(corridors, start, size=260, beliefs_of=1))
    other.render(start)
    assert other.frame().shape == render_frame(corridors, start, size=180).shape
    other.close()
    window.render(start)  # still open after the other one closed
    np.testing.assert_array_equal(window.frame(), render_frame(corridors, start, size=260))
    window.close()
    window.close()
