"""Datasets, the client and the service import without the simulator: no MuJoCo, no torch,
no environment module and no ``MUJOCO_GL`` set, in a fresh interpreter (this test process
has loaded everything already)."""

from __future__ import annotations

import os
import subprocess
import sys

HEAVY = ("mujoco", "torch", "sim.env", "sim.assets", "sim._gl")


def _fresh(code: str, *flags: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    return subprocess.run(
        [sys.executable, *flags, "-c", code], capture_output=True, text=True, timeout=300, check=True, env=env
    )


def test_datasets_client_and_service_load_no_simulator() -> None:
    code = (
        "import os, sys; import rhyme_data, rhyme_data.cli, rhyme_common, client, server.app;"
        f"print([m for m in {HEAVY!r} if m in sys.modules], os.environ.get('MUJOCO_GL'))"
    )
    assert _fresh(code).stdout.split() == ["[]", "None"]


def test_importing_sim_sets_nothing_and_registers_nothing() -> None:
    code = (
        "import os, sys; import sim, sim.tasks, sim.constants;"
        "print(os.environ.get('MUJOCO_GL'), 'mujoco' in sys.modules, 'gymnasium' in sys.modules)"
    )
    assert _fresh(code).stdout.split() == ["None", "False", "False"]


def test_a_module_that_imports_mujoco_chooses_headless_rendering_first() -> None:
    code = "import os; import sim.assets; print(os.environ.get('MUJOCO_GL'))"
    assert _fresh(code).stdout.split() == ["egl"]


def test_the_import_profile_of_client_and_service_has_no_mujoco() -> None:
    profile = _fresh("import client; import server.app", "-X", "importtime").stderr
    assert "import time:" in profile  # the profile is there
    lines = [line for line in profile.splitlines() if "mujoco" in line]
    assert not lines, lines
