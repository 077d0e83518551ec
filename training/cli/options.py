"""What the training commands share: ``--set KEY=VALUE`` overrides and the invocation's own
command line (the ``command`` a results file names)."""

from __future__ import annotations

import json


def parse_settings(items: list[str]) -> dict:
    """``["a=1", "b=[2, 3]", "c=ddpm"]`` -> ``{"a": 1, "b": [2, 3], "c": "ddpm"}`` (JSON, else text)."""
    out: dict = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set takes KEY=VALUE, got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = tuple(value) if isinstance(value, list) else value
    return out


def config_overrides(items: list[str] | None, **options) -> dict:
    """The ``--set KEY=VALUE`` items with the command's own options (those given) merged in.

    A field given both ways with different values is an error that names both, rather than
    Python's "got multiple values for keyword argument".
    """
    out = parse_settings(items or [])
    for key, value in options.items():
        if value is None:
            continue
        if key in out and out[key] != value:
            raise ValueError(
                f"--set {key}={out[key]!r} contradicts --{key.replace('_', '-')} {value!r}; give one"
            )
        out[key] = value
    return out


def command_line() -> str:
    """This invocation as a ``rhyme ...`` command line (what a results file names as its command)."""
    import shlex
    import sys

    return " ".join(["rhyme", *(shlex.quote(a) for a in sys.argv[1:])])
