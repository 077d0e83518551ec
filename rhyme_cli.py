"""The `rhyme` command: one entry point that gathers the sub-commands.

Each package keeps its commands next to the code they drive (``sim/cli.py``,
``retrieval/cli.py``, ``server/cli.py``, ``training/cli.py``) and exposes a
``register(app)`` function. Heavy imports (mujoco, torch, faiss) happen inside
the commands, so ``rhyme --help`` stays fast.
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="rhyme",
    help="RHyME: one-shot imitation under mismatched execution.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Modules that add commands to `app`; a module that does not exist yet is skipped,
# so the CLI grows as the packages do.
_COMMAND_MODULES = ("sim.cli", "retrieval.cli", "server.cli", "training.cli")

for _name in _COMMAND_MODULES:
    try:
        _module = importlib.import_module(_name)
    except ModuleNotFoundError as exc:  # only tolerate the module itself missing
        if exc.name != _name:
            raise
        continue
    _module.register(app)


if __name__ == "__main__":
    app()
