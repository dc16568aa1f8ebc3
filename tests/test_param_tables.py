"""The typed tables (`EstimationParams`, `BehaviorParams`, `FeatureParams`,
`LearningParams`, the controllers' params): each holds every built-in key of its table,
with the value the world file gives, so a key added to the schema cannot be forgotten."""

from __future__ import annotations

from dataclasses import fields

import pytest

from robopursuit.behaviors import BehaviorParams
from robopursuit.controllers import DirectionalParams, GreedyParams
from robopursuit.estimation import EstimationParams
from robopursuit.features import FeatureParams
from robopursuit.learning import LearningParams
from robopursuit.world import builtin_schema, bundled_worlds, load_world

#: table → (typed object, fields that are not keys of the table).
TABLES = {
    "estimation": (EstimationParams, ()),
    "behaviors": (BehaviorParams, ("table",)),
    "features": (FeatureParams, ()),
    "learning": (LearningParams, ()),
    "controllers.directional": (DirectionalParams, ()),
    "controllers.greedy": (GreedyParams, ()),
}


@pytest.mark.parametrize("table", TABLES)
def test_typed_table_has_every_builtin_key(table: str) -> None:
    cls, extra = TABLES[table]
    names = {f.name for f in fields(cls)} - set(extra)
    assert names == set(builtin_schema()[table])


@pytest.mark.parametrize("table", TABLES)
def test_typed_table_holds_the_world_values(table: str) -> None:
    cls, extra = TABLES[table]
    world = load_world(bundled_worlds()["classic"]).with_overrides(
        estimation={"ukf_gate_nis": 12.5, "particle_count": 17},
        behaviors={"flank_radius_m": 2, "pursuer": ["chase", "flank"]},
        features={"near_m": 1.5}, learning={"gamma": 0.9})
    typed = cls.from_world(world)
    for f in fields(cls):
        if f.name in extra:
            continue
        value = world.params[table][f.name]
        got = getattr(typed, f.name)
        assert got == (tuple(value) if isinstance(value, list) else value), f.name
        assert not isinstance(got, list)  # frozen all the way down


def test_behavior_context_settings_follow_the_world() -> None:
    world = load_world(bundled_worlds()["classic"]).with_overrides(behaviors={"flank_radius_m": 2})
    settings = BehaviorParams.from_world(world)
    assert settings.flank_radius_m == 2.0 and isinstance(settings.flank_radius_m, float)
    assert settings.names("pursuer") == tuple(world.params["behaviors"]["pursuer"])
    assert dict(settings.table) == dict(world.params["behaviors"])
