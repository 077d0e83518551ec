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
