"""What every ``rhyme`` command shares: the usage-error exit and the ``--seeds`` parser."""

from __future__ import annotations

from typing import NoReturn

import typer


def fail(message: str) -> NoReturn:
    """One line on stderr, exit status 2: how every ``rhyme`` command reports a usage error."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def parse_seeds(spec: str) -> list[int]:
    """``"0-49"``, ``"3"`` or ``"1,5,9"`` -> seeds."""
    seeds: list[int] = []
    try:
        for part in spec.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"bad --seeds {spec!r}: use a range like 0-49 or a list like 1,5,9") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"bad --seeds {spec!r}: need one or more non-negative seeds")
    return seeds
