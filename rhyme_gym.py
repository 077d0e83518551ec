"""``rhyme/FrankaKitchen-v0`` in Gymnasium's registry from the moment Gymnasium is imported.

Gymnasium 1.0 dropped the entry-point plugins through which a package could register its
environments without being imported, so ``gym.make("rhyme/FrankaKitchen-v0")`` would need
an import of ours first. The install writes ``rhyme_gym.pth`` (``setup.py``), whose one
line calls ``install()`` at interpreter start-up: a one-shot import hook that registers the
environment right after ``gymnasium`` itself has loaded. Nothing else is imported at
start-up (not MuJoCo, not ``sim``); the entry point is a string, so the environment's code
(and MuJoCo, with ``MUJOCO_GL`` chosen first by ``sim/_gl.py``) loads only when ``gym.make``
builds one.

This module is the one home of the registration; ``sim`` registers through it too, and only
when Gymnasium is already loaded (``gym.make("sim:rhyme/FrankaKitchen-v0")`` imports ``sim``).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

ENV_ID = "rhyme/FrankaKitchen-v0"
ENTRY_POINT = "sim.env:FrankaKitchenEnv"
MAX_EPISODE_STEPS = 280


def register_env() -> None:
    """Register the kitchen with Gymnasium (once; later calls do nothing)."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS)


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: on the first ``import gymnasium`` it wraps the real loader so
    that ``register_env`` runs once the package has executed, then leaves ``sys.meta_path``."""

    def find_spec(self, name, path=None, target=None):  # noqa: ANN001 - the finder protocol
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot; and the lookup below must not find us again
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        load = spec.loader.exec_module

        def exec_module(module) -> None:  # noqa: ANN001
            load(module)
            register_env()

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def install() -> None:
    """Register now if Gymnasium is already loaded, else as soon as it is (the .pth's call)."""
    if "gymnasium" in sys.modules:
        register_env()
    elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterGymnasium())
