"""Shared fixtures: the bundled worlds and a place for scratch world files."""

from __future__ import annotations

import pytest

from robopursuit.world import World, bundled_worlds, load_world


@pytest.fixture(scope="session")
def worlds() -> dict[str, World]:
    """Every bundled world, loaded once."""
    return {name: load_world(path) for name, path in bundled_worlds().items()}


@pytest.fixture(scope="session")
def small(worlds: dict[str, World]) -> World:
    """The quick test maze."""
    return worlds["small"]


@pytest.fixture(autouse=True)
def no_windows(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests never open a window, display or not: pygame draws with SDL's dummy driver
    (tests of the headless path unset it themselves)."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
