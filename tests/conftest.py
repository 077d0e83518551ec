"""Shared fixtures. Heavy artefacts (the tiny dataset) are built once per test session."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """The ``tiny`` preset generated once (about 1-2 minutes on 2 cores)."""
    from sim.generate import generate

    out = tmp_path_factory.mktemp("data") / "tiny"
    generate("tiny", out, workers=2, seed=0, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_reproduction(tiny_dataset, tmp_path_factory):
    """``rhyme reproduce --preset tiny`` on the tiny dataset, run once: encoders, stores and
    policies of every demonstrator and mode, listed in ``RUN/manifest.json``."""
    from training.reproduce import PRESETS, reproduce

    out = tmp_path_factory.mktemp("reproduce") / "tiny"
    reproduce(PRESETS["tiny"], out, data=tiny_dataset, progress=False)
    return out


# pytest-timeout's default (``timeout`` in pyproject.toml) is for unit tests. The slow lane runs
# real servers and the whole pipeline, and the first test that asks for a pipeline fixture pays
# for building it (the tiny dataset, then the tiny reproduction: minutes on 2 busy cores), so
# those items get this much longer limit instead.
SLOW_TIMEOUT_S = 1200
HEAVY_FIXTURES = frozenset({"tiny_dataset", "tiny_reproduction"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Give every item marked ``slow`` (or using a pipeline fixture) ``SLOW_TIMEOUT_S``, unless
    it carries its own ``@pytest.mark.timeout``."""
    for item in items:
        if item.get_closest_marker("timeout") is not None:
            continue
        heavy = HEAVY_FIXTURES.intersection(getattr(item, "fixturenames", ()))
        if item.get_closest_marker("slow") is not None or heavy:
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))
