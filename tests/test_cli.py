"""The command lines: every option says what it does, one preset default, and the aliases."""

from __future__ import annotations

import typer
from typer.core import TyperOption
from typer.testing import CliRunner

from client.cli import app as client_app
from rhyme_cli import app


def _options(command, path):
    subs = getattr(command, "commands", None)
    if subs:
        for name, sub in subs.items():
            yield from _options(sub, [*path, name])
    else:
        for param in command.params:
            if isinstance(param, TyperOption) and param.name != "help":
                yield " ".join(path), param


def test_every_option_of_every_command_has_help() -> None:
    found = [
        (where, option)
        for root, name in ((app, "rhyme"), (client_app, "rhyme-client"))
        for where, option in _options(typer.main.get_command(root), [name])
    ]
    assert len(found) > 80
    missing = [f"{where} {option.opts[0]}" for where, option in found if not option.help]
    assert not missing, missing
    presets = {where: option.default for where, option in found if option.name in ("preset", "preset_name")}
    assert set(presets.values()) == {"small"}, presets


def test_policy_eval_and_its_alias() -> None:
    runner = CliRunner()
    for args in (["policy", "eval", "--help"], ["eval", "--help"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0 and "Task Recall" in result.output and "--policy" in result.output
