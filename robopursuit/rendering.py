"""Rendering: a `World` and a `StepRecord` → an RGB frame (gymnasium ``rgb_array``) or a window.

What a frame shows: the walls and obstacles, the pellets still on the board, every robot
at its true position (scared pursuers in blue), and optionally what one observer believes:
a 2σ covariance ellipse and the mean of every other robot, the grid filter's belief as a
heat map and the particle filter's particles as dots when the estimator has them.

Frames are drawn with pygame on an offscreen ``Surface`` (no window, no display needed);
pygame is imported on first use, so importing this module costs nothing. `HumanRenderer`
shows the same frames in a window when there is a display.

Pixel convention: row 0 is the arena's *northern* edge (y up in the world, down in the
image), column 0 its western edge; a frame is ``(height_px, width_px, 3)`` uint8.

The colours and the ellipse geometry here are shared with `recording`, so a frame and a
Rerun recording of the same step look alike.
"""

from __future__ import annotations

import os
import sys
import warnings
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from robopursuit.geometry import distance_to_segments, point_in_polygon
from robopursuit.world import World

if TYPE_CHECKING:
    from robopursuit.estimation import Beliefs
    from robopursuit.simulation import StepRecord

# -- colours (RGB) -----------------------------------------------------------------------

BACKGROUND_RGB = (12, 12, 18)
WALL_FILL_RGB = (24, 34, 120)
WALL_EDGE_RGB = (80, 120, 255)
PELLET_RGB = (250, 220, 180)
POWER_PELLET_RGB = (255, 255, 255)
EVADER_RGB = (255, 220, 0)
SCARED_RGB = (70, 110, 255)
#: Pursuer colours in robot order: the Berkeley ghosts first, then more distinct hues.
PURSUER_RGB = ((230, 40, 40), (255, 140, 200), (0, 210, 230), (255, 150, 30),
               (160, 100, 255), (90, 200, 90), (200, 200, 200), (150, 90, 40))
#: Colours for missing measurements, by `sensors.Status` value.
MISS_RGB = {2: (130, 130, 130), 3: (200, 60, 60), 4: (230, 160, 40)}
#: Behaviour colours (tab10); a behaviour name always maps to the same one.
BEHAVIOR_PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
                    (148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127),
                    (188, 189, 34), (23, 190, 207))
#: Size of one pellet relative to the evader's radius (drawing only).
PELLET_RADIUS_FACTOR = 0.25
POWER_PELLET_RADIUS_FACTOR = 0.55
#: Radius of a particle's dot (m).
PARTICLE_RADIUS_M = 0.09
#: Opacity of a particle whose weight is a uniform cloud's (w·n = 1): a spread cloud stays
#: faint, and the particles that carry the belief stand out.
PARTICLE_ALPHA_UNIFORM = 150


def robot_colors(world: World) -> np.ndarray:
    """(N, 3) uint8 identity colour of every robot: pursuers by index, the evader yellow."""
    out = np.zeros((world.n_robots, 3), dtype=np.uint8)
    k = 0
    for i, robot in enumerate(world.robots):
        if robot.role == "evader":
            out[i] = EVADER_RGB
        else:
            out[i] = PURSUER_RGB[k % len(PURSUER_RGB)]
            k += 1
    return out


def behavior_color(name: str) -> tuple[int, int, int]:
    """A stable colour for a behaviour name (the same in every run and every recording)."""
    return BEHAVIOR_PALETTE[zlib.crc32(name.encode()) % len(BEHAVIOR_PALETTE)]


# -- geometry shared with the recorder ---------------------------------------------------


def ellipse_points(mean_m: np.ndarray, cov_m2: np.ndarray, n_sigma: float = 2.0,
                   n: int = 48) -> np.ndarray:
    """Closed outlines of covariance ellipses, batched.

    The outline is ``mean + n_sigma · L · u`` for u on the unit circle, with L the
    Cholesky factor of the covariance (any square root traces the same ellipse; the
    closed-form 2×2 factor is cheaper than an eigen-decomposition).

    Args:
        mean_m: (..., 2) centres.
        cov_m2: (..., 2, 2) symmetric positive semi-definite covariances.
        n_sigma: how many standard deviations the outline encloses.
        n: segments per outline.

    Returns:
        (..., n + 1, 2) points in the covariances' float type; the last equals the first,
        so a polyline closes.
    """
    a = np.maximum(cov_m2[..., 0, 0], 0.0)
    l11 = np.sqrt(a)
    l21 = np.where(l11 > 0, cov_m2[..., 1, 0] / np.where(l11 > 0, l11, 1.0), 0.0)
    l22 = np.sqrt(np.maximum(cov_m2[..., 1, 1] - l21 * l21, 0.0))
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    c, s = np.cos(t).astype(cov_m2.dtype), np.sin(t).astype(cov_m2.dtype)
    c[-1], s[-1] = c[0], s[0]  # exactly closed
    # Written straight into the output: this runs on whole batches of steps × pairs.
    out = np.empty((*l11.shape, n + 1, 2), dtype=np.result_type(mean_m, cov_m2))
    np.multiply((n_sigma * l11)[..., None], c, out=out[..., 0])
    out[..., 0] += mean_m[..., 0, None]
    np.multiply((n_sigma * l21)[..., None], c, out=out[..., 1])
    out[..., 1] += (n_sigma * l22)[..., None] * s
    out[..., 1] += mean_m[..., 1, None]
    return out


def particle_alpha(weights: np.ndarray, count: int | np.ndarray) -> np.ndarray:
    """uint8 opacity of particles of `weights` in clouds of `count` particles: in
    proportion to w·count (`PARTICLE_ALPHA_UNIFORM` for a uniform cloud's share), at least
    70 so every particle shows."""
    share = np.asarray(weights, dtype=float) * count
    return np.clip(PARTICLE_ALPHA_UNIFORM * share, 70, 255).astype(np.uint8)


def solid_mask(world: World, pixel_m: float) -> np.ndarray:
    """(ny, nx) bool raster of everything solid (map walls, wall segments, obstacles).

    Row 0 is the *southern* row (world grid convention); pixel (iy, ix) is solid when its
    centre lies inside a solid.

    Args:
        world: the world.
        pixel_m: edge of one raster pixel in metres.
    """
    arena = world.arena
    nx = max(1, int(np.ceil(arena.width_m / pixel_m - 1e-9)))
    ny = max(1, int(np.ceil(arena.height_m / pixel_m - 1e-9)))
    xs = (np.arange(nx) + 0.5) * pixel_m
    ys = (np.arange(ny) + 0.5) * pixel_m
    gx, gy = np.meshgrid(xs, ys)  # (ny, nx)
    solid = np.zeros((ny, nx), dtype=bool)
    for x0, y0, x1, y1 in arena.wall_boxes_m:
        solid |= (gx >= x0) & (gx < x1) & (gy >= y0) & (gy < y1)
    points = np.stack([gx.ravel(), gy.ravel()], axis=1)
    if arena.wall_segments_m.shape[0]:
        near = distance_to_segments(points, arena.wall_segments_m) <= arena.wall_thickness_m / 2
        solid |= near.reshape(ny, nx)
    for poly in arena.obstacles_m:
        solid |= point_in_polygon(points, poly).reshape(ny, nx)
    return solid


# -- frames ------------------------------------------------------------------------------


def has_display() -> bool:
    """True when a window can be opened (an X11 or Wayland display, or macOS/Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _pygame() -> Any:
    """Import pygame on first use, without its banner."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - pygame is a dependency
        raise ImportError("rendering needs pygame: pip install pygame") from exc
    return pygame


@dataclass(frozen=True)
class PixelMap:
    """Where the arena lands in a frame.

    Attributes:
        width_px, height_px: frame size.
        scale_px_per_m: pixels per metre (the same on both axes).
        offset_px: (2,) pixel position of the arena's north-west corner.
        height_m: arena height (to turn y up into rows down).
    """

    width_px: int
    height_px: int
    scale_px_per_m: float
    offset_px: tuple[float, float]
    height_m: float

    @classmethod
    def fit(cls, world: World, size: int | tuple[int, int]) -> PixelMap:
        """The map for `render_frame`'s `size` (see there)."""
        w_m, h_m = world.arena.width_m, world.arena.height_m
        if isinstance(size, (int, np.integer)):
            if size < 8:
                raise ValueError(f"size must be at least 8 pixels, got {size}")
            scale = size / max(w_m, h_m)
            width, height = max(1, round(w_m * scale)), max(1, round(h_m * scale))
            return cls(width, height, scale, (0.0, 0.0), h_m)
        width, height = int(size[0]), int(size[1])
        if width < 8 or height < 8:
            raise ValueError(f"size must be at least 8×8 pixels, got {size}")
        scale = min(width / w_m, height / h_m)
        return cls(width, height, scale, ((width - w_m * scale) / 2, (height - h_m * scale) / 2),
                   h_m)

    def to_pixels(self, points_m: np.ndarray) -> np.ndarray:
        """(..., 2) world points in metres → (..., 2) float pixel coordinates (column, row)."""
        p = np.asarray(points_m, dtype=float)
        col = self.offset_px[0] + p[..., 0] * self.scale_px_per_m
        row = self.offset_px[1] + (self.height_m - p[..., 1]) * self.scale_px_per_m
        return np.stack([col, row], axis=-1)


class FrameRenderer:
    """Draws frames of one world at one size; keeps the static background between frames.

    Args:
        world: the world to draw.
        size: longest side of the frame in pixels (the other follows the arena's aspect
            ratio), or an exact ``(width_px, height_px)`` into which the arena is fitted and
            centred.
    """

    def __init__(self, world: World, size: int | tuple[int, int] = 640) -> None:
        self.world = world
        self.pixels = PixelMap.fit(world, size)
        self.colors = robot_colors(world)
        self.radii_m = np.array([r.radius_m for r in world.robots])
        evader_r = world.robots[world.evader_index].radius_m
        self._pellet_r_m = PELLET_RADIUS_FACTOR * evader_r
        self._power_r_m = POWER_PELLET_RADIUS_FACTOR * evader_r
        self._pg = _pygame()
        self._background = self._draw_background()

    @property
    def shape(self) -> tuple[int, int, int]:
        """Frame shape ``(height_px, width_px, 3)``."""
        return (self.pixels.height_px, self.pixels.width_px, 3)

    def _draw_background(self) -> Any:
        pg, pm, arena = self._pg, self.pixels, self.world.arena
        surface = pg.Surface((pm.width_px, pm.height_px))
        surface.fill(BACKGROUND_RGB)
        s = pm.scale_px_per_m
        for x0, y0, x1, y1 in arena.wall_boxes_m:
            (c0, r0), (c1, r1) = pm.to_pixels(np.array([[x0, y1], [x1, y0]]))
            left, top = round(c0), round(r0)
            surface.fill(WALL_FILL_RGB, pg.Rect(left, top, max(1, round(c1) - left),
                                                max(1, round(r1) - top)))
        for poly in arena.obstacles_m:
            pg.draw.polygon(surface, WALL_FILL_RGB, pm.to_pixels(poly).tolist())
        width = max(1, round(arena.wall_thickness_m * s))
        for seg in arena.wall_segments_m:
            a, b = pm.to_pixels(seg.reshape(2, 2))
            pg.draw.line(surface, WALL_FILL_RGB, a.tolist(), b.tolist(), width)
        edge_px = max(1, round(0.04 * s))
        for edge in arena.sight_edges_m:
            a, b = pm.to_pixels(edge.reshape(2, 2))
            pg.draw.line(surface, WALL_EDGE_RGB, a.tolist(), b.tolist(), edge_px)
        return surface

    def render(self, record: StepRecord | None, beliefs_of: int | None = None) -> np.ndarray:
        """One frame; see `render_frame`."""
        return self._pg.surfarray.array3d(self.draw(record, beliefs_of)).transpose(1, 0, 2).copy()

    def draw(self, record: StepRecord | None, beliefs_of: int | None = None) -> Any:
        """Like `render` but returns the pygame ``Surface`` (for windows)."""
        pg, pm, world = self._pg, self.pixels, self.world
        s = pm.scale_px_per_m
        surface = self._background.copy()
        arena = world.arena
        pellets_left = (np.ones(len(arena.pellets_m), bool) if record is None
                        else record.pellets_left)
        power_left = (np.ones(len(arena.power_pellets_m), bool) if record is None
                      else record.power_left)
        for pts, left, r_m, rgb in ((arena.pellets_m, pellets_left, self._pellet_r_m, PELLET_RGB),
                                    (arena.power_pellets_m, power_left, self._power_r_m,
                                     POWER_PELLET_RGB)):
            r_px = max(1.0, r_m * s)
            for c in pm.to_pixels(pts[left]):
                pg.draw.circle(surface, rgb, c.tolist(), r_px)
        if record is None:
            positions = np.array([r.start_m for r in world.robots], dtype=float)
            scared = np.zeros(world.n_robots, dtype=bool)
        else:
            positions, scared = record.positions_m, record.scared_s > 0
        if record is not None and beliefs_of is not None:
            if not 0 <= beliefs_of < world.n_robots:
                raise ValueError(f"beliefs_of must be a robot index in [0, {world.n_robots}), "
                                 f"got {beliefs_of}")
            self._draw_beliefs(surface, record, beliefs_of)
        centres = pm.to_pixels(positions)
        for i, c in enumerate(centres):
            rgb = SCARED_RGB if scared[i] else tuple(int(v) for v in self.colors[i])
            pg.draw.circle(surface, rgb, c.tolist(), max(2.0, self.radii_m[i] * s))
        return surface

    def _draw_beliefs(self, surface: Any, record: StepRecord, observer: int) -> None:
        pg, pm = self._pg, self.pixels
        beliefs = record.beliefs
        others = [j for j in range(self.world.n_robots) if j != observer]
        if beliefs.cell_mass is not None:
            mass = beliefs.cell_mass[observer, others].sum(axis=0)  # (ny, nx), iy=0 south
            peak = float(mass.max())
            if peak > 0:
                ny, nx = mass.shape
                heat = pg.Surface((nx, ny), pg.SRCALPHA)
                rgb = pg.surfarray.pixels3d(heat)
                rgb[...] = (255, 120, 0)
                del rgb
                alpha = pg.surfarray.pixels_alpha(heat)
                alpha[...] = (np.sqrt(mass / peak) * 180).astype(np.uint8)[::-1].T
                del alpha
                cell_px = beliefs.cell_m * pm.scale_px_per_m
                heat = pg.transform.scale(heat, (max(1, round(nx * cell_px)),
                                                 max(1, round(ny * cell_px))))
                top_left = pm.to_pixels(np.array([0.0, ny * beliefs.cell_m]))
                surface.blit(heat, top_left.round().tolist())
        if beliefs.particles_m is not None and beliefs.particle_weights is not None:
            self._draw_particles(surface, beliefs, observer, others)
        outlines = pm.to_pixels(ellipse_points(beliefs.mean_m[observer, others],
                                               beliefs.cov_m2[observer, others]))
        means = pm.to_pixels(beliefs.mean_m[observer, others])
        for j, outline, mean in zip(others, outlines, means, strict=True):
            rgb = tuple(int(v) for v in self.colors[j])
            pg.draw.lines(surface, rgb, True, outline.tolist(), 2)
            x, y = mean.tolist()
            pg.draw.line(surface, rgb, (x - 4, y), (x + 4, y), 2)
            pg.draw.line(surface, rgb, (x, y - 4), (x, y + 4), 2)

    def _draw_particles(self, surface: Any, beliefs: Beliefs, observer: int,
                        others: list[int]) -> None:
        """The particles of `observer`'s beliefs of `others` (those with weight), as dots in
        each target's colour, opacity by weight (`particle_alpha`)."""
        pg, pm = self._pg, self.pixels
        assert beliefs.particles_m is not None and beliefs.particle_weights is not None
        overlay = pg.Surface(surface.get_size(), pg.SRCALPHA)
        radius = max(1.0, PARTICLE_RADIUS_M * pm.scale_px_per_m)
        for j in others:
            w = beliefs.particle_weights[observer, j]
            kept = w > 0.0
            points = pm.to_pixels(beliefs.particles_m[observer, j][kept]).tolist()
            rgb = tuple(int(v) for v in self.colors[j])
            for point, a in zip(points, particle_alpha(w[kept], int(kept.sum())).tolist(),
                                strict=True):
                pg.draw.circle(overlay, (*rgb, a), point, radius)
        surface.blit(overlay, (0, 0))


_RENDERERS: dict[tuple[int, Any], FrameRenderer] = {}


def render_frame(world: World, record: StepRecord | None, size: int | tuple[int, int] = 640,
                 beliefs_of: int | None = None) -> np.ndarray:
    """An RGB frame of one step, for gymnasium's ``rgb_array`` mode.

    Args:
        world: the world being simulated.
        record: the step to draw (None: the empty board with robots at their starts).
        size: longest side in pixels (the other follows the arena's aspect ratio), or an
            exact ``(width_px, height_px)`` into which the arena is fitted and centred.
        beliefs_of: index of a robot whose beliefs of the others to draw (2σ ellipses and
            means in the target's colour; the grid heat map when the estimator has one).

    Returns:
        ``(height_px, width_px, 3)`` uint8; row 0 is the arena's northern edge.
    """
    key = (id(world), size if isinstance(size, int) else tuple(size))
    renderer = _RENDERERS.get(key)
    if renderer is None or renderer.world is not world:
        if len(_RENDERERS) >= 8:  # a few worlds at a time; keep memory bounded
            _RENDERERS.clear()
        renderer = _RENDERERS[key] = FrameRenderer(world, size)
    return renderer.render(record, beliefs_of)


class NoDisplayWarning(UserWarning):
    """Human rendering was asked for, but no window can be shown (no usable display)."""


#: SDL video drivers that draw without showing anything.
_INVISIBLE_DRIVERS = ("dummy", "offscreen")
#: Open `HumanRenderer`s: pygame has one display per process, closed with the last one.
_open_windows = 0


def _init_display(pg: Any, driver: str | None) -> None:
    """``pygame.display.init()``, with SDL's video driver forced to `driver` if given.

    The variable is set only while SDL reads it, so the process environment (and a
    later renderer's choice) is left as it was.
    """
    if driver is None:
        pg.display.init()
        return
    old = os.environ.get("SDL_VIDEODRIVER")
    os.environ["SDL_VIDEODRIVER"] = driver
    try:
        pg.display.init()
    finally:
        if old is None:
            del os.environ["SDL_VIDEODRIVER"]
        else:
            os.environ["SDL_VIDEODRIVER"] = old


class HumanRenderer:
    """Shows frames in a window (gymnasium's ``human`` mode).

    With a display it opens a pygame window and holds `fps`; closing the window (its
    close button) makes later `render` calls no-ops. Without one (no ``DISPLAY`` or
    ``WAYLAND_DISPLAY``, or a display SDL cannot reach) it warns once with
    `NoDisplayWarning` and draws into SDL's invisible dummy driver, so code that renders
    keeps working headless; `visible` tells which. An ``SDL_VIDEODRIVER`` set by the
    user is obeyed (``dummy`` then draws invisibly without a warning: it was asked for).

    pygame has one display per process: renderers open at the same time share its
    window (it shows the latest frame), and it closes with the last of them.

    Args:
        world: the world to draw.
        size: as for `render_frame`.
        fps: frames per second to hold to in a visible window (None: as fast as frames
            come; an invisible window never waits).
        title: window title.
    """

    def __init__(self, world: World, size: int | tuple[int, int] = 640,
                 fps: float | None = None, title: str = "robopursuit") -> None:
        global _open_windows
        self.frames = FrameRenderer(world, size)
        pg = self.frames._pg
        self._size = (self.frames.pixels.width_px, self.frames.pixels.height_px)
        requested = os.environ.get("SDL_VIDEODRIVER")
        reason = None
        if not pg.display.get_init():
            if requested is None and not has_display():
                reason = "no display (DISPLAY and WAYLAND_DISPLAY are unset)"
                _init_display(pg, "dummy")
            else:
                try:
                    _init_display(pg, None)
                    pg.display.set_mode(self._size)
                except pg.error as exc:
                    reason = f"pygame could not open a window ({exc})"
                    pg.display.quit()
                    _init_display(pg, "dummy")
        #: The SDL video driver in use ("x11", "wayland", ...; "dummy" when invisible).
        self.driver = str(pg.display.get_driver())
        #: Whether the window can be seen.
        self.visible = self.driver not in _INVISIBLE_DRIVERS
        if reason is None and not self.visible and requested not in _INVISIBLE_DRIVERS:
            reason = (f"SDL found no usable display and chose its {self.driver!r} video "
                      f"driver (is DISPLAY={os.environ.get('DISPLAY', '')!r} reachable?)")
        if reason is not None:
            warnings.warn(f"{reason}: render_mode='human' shows nothing; use "
                          "render_mode='rgb_array' for frames", NoDisplayWarning,
                          stacklevel=2)
        self._window = pg.display.set_mode(self._size)
        pg.display.set_caption(title)
        _open_windows += 1
        self._clock = pg.time.Clock()
        self.fps = fps
        self.closed = False

    def render(self, record: StepRecord | None, beliefs_of: int | None = None) -> None:
        """Draw one step into the window (a no-op once the user or `close` closed it)."""
        if self.closed:
            return
        pg = self.frames._pg
        for event in pg.event.get():
            if event.type == pg.QUIT:
                self.close()
                return
        window = pg.display.get_surface()
        if window is None or window.get_size() != self._size:  # another renderer's size
            window = pg.display.set_mode(self._size)
        self._window = window
        window.blit(self.frames.draw(record, beliefs_of), (0, 0))
        pg.display.flip()
        if self.fps and self.visible:
            self._clock.tick(self.fps)

    def frame(self) -> np.ndarray:
        """What the window shows now, as ``(height_px, width_px, 3)`` uint8 (for tests)."""
        pg = self.frames._pg
        return pg.surfarray.array3d(self._window).transpose(1, 0, 2).copy()

    def close(self) -> None:
        """Close the window (idempotent); the display closes with the last renderer."""
        global _open_windows
        if self.closed:
            return
        self.closed = True
        _open_windows = max(0, _open_windows - 1)
        if _open_windows == 0:
            self.frames._pg.display.quit()


__all__ = [
    "BEHAVIOR_PALETTE",
    "EVADER_RGB",
    "PURSUER_RGB",
    "SCARED_RGB",
    "FrameRenderer",
    "HumanRenderer",
    "NoDisplayWarning",
    "PixelMap",
    "behavior_color",
    "ellipse_points",
    "has_display",
    "render_frame",
    "robot_colors",
    "solid_mask",
]
