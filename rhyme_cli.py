"""The `rhyme` command: one entry point that gathers the sub-commands.

Each package keeps its commands next to the code they drive (``sim/cli.py``,
``rhyme_data/cli.py``, ``retrieval/cli.py``, ``server/cli.py``, ``training/cli/``) as
module-level functions and Typer sub-apps, and a ``register(app)`` that adds them here
(``sim/cli.py`` adds ``generate`` to the ``data`` group of ``rhyme_data/cli.py``). Heavy
imports (mujoco, torch, faiss) happen inside the commands, so ``rhyme --help`` stays fast.
"""

from __future__ import annotations

import typer

import retrieval.cli
import rhyme_data.cli
import server.cli
import sim.cli
import training.cli

app = typer.Typer(
    name="rhyme",
    help="RHyME: one-shot imitation under mismatched execution.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for _module in (sim.cli, rhyme_data.cli, retrieval.cli, server.cli, training.cli):
    _module.register(app)


if __name__ == "__main__":
    app()
