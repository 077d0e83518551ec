"""`rhyme encoder ...`, `rhyme policy ...` and `rhyme reproduce` (thin: the work lives in ``training``).

One module per command group (``encoder.py``, ``policy.py``, ``reproduce.py``); ``register(app)``
adds them to the top-level app. ``rhyme policy eval`` is the policy evaluation; ``rhyme eval``
stays as its alias. Heavy imports (torch) happen inside the command bodies so that
``rhyme --help`` stays fast.
"""

from __future__ import annotations

import typer

from training.cli.encoder import encoder_app
from training.cli.options import config_overrides, parse_settings
from training.cli.policy import eval_command, policy_app
from training.cli.reproduce import reproduce_combine_command, reproduce_command, reproduce_q5_command

__all__ = ["config_overrides", "parse_settings", "register"]


def register(app: typer.Typer) -> None:
    """Add the training package's command groups to the top-level ``rhyme`` app."""
    policy_app.command("eval")(eval_command)
    app.add_typer(encoder_app, name="encoder")
    app.add_typer(policy_app, name="policy")
    app.command("reproduce")(reproduce_command)
    app.command("reproduce-q5")(reproduce_q5_command)
    app.command("reproduce-combine")(reproduce_combine_command)
    app.command("eval", help="Alias of `rhyme policy eval`: Task Recall and Task Imprecision.")(eval_command)
