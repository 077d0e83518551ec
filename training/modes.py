"""The training modes, defined once (torch-free, so the server can import them).

* ``xskill``: the prompt is the demonstrator video itself (no pairing);
* ``rhyme-ot`` / ``rhyme-tcc``: robot episodes paired with demonstrator videos imagined by
  retrieval under the OT or the TCC metric (``retrieval.imagine``);
* ``oracle``: the true paired demonstrator videos (OraclePairing, an upper bound).
"""

from __future__ import annotations

MODES = ("xskill", "rhyme-ot", "rhyme-tcc", "oracle")
DEFAULT_MODE = "rhyme-ot"


def metric_of(mode: str) -> str | None:
    """The Imagine-Demo metric of a ``rhyme-*`` mode ("ot" or "tcc"); None for the others."""
    return mode.split("-", 1)[1] if mode.startswith("rhyme-") else None
