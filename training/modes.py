"""The training modes, defined once (torch-free, so the server can import them).

* ``xskill``: the paper's XSkill: trained on robot-video prompts only, prompted by the
  demonstrator video at test time, on the encoder's raw embeddings (as the reference);
* ``xskill+whiten``: the same on embeddings whitened per embodiment (an unsupervised domain
  adaptation of ours, not in the paper: ``training.encoder.whitening``);
* ``rhyme-ot`` / ``rhyme-tcc``: robot episodes paired with demonstrator videos imagined by
  retrieval under the OT or the TCC metric (``retrieval.imagine``);
* ``oracle``: the true paired demonstrator videos (OraclePairing, an upper bound).

An addition of ours to a paper's mode is a mode of its own, named ``<mode>+<addition>``, so
that the row named after the paper's method is the paper's method.
"""

from __future__ import annotations

MODES = ("xskill", "xskill+whiten", "rhyme-ot", "rhyme-tcc", "oracle")
DEFAULT_MODE = "rhyme-ot"
WHITEN = "+whiten"


def base_mode(mode: str) -> str:
    """The paper's mode a mode builds on ("xskill+whiten" -> "xskill"): it says the prompts."""
    return mode.removesuffix(WHITEN)


def metric_of(mode: str) -> str | None:
    """The Imagine-Demo metric of a ``rhyme-*`` mode ("ot" or "tcc"); None for the others."""
    mode = base_mode(mode)
    return mode.split("-", 1)[1] if mode.startswith("rhyme-") else None


def encoder_whitening(mode: str) -> bool | None:
    """Which embeddings a mode's row is defined on: True (whitened per embodiment) for a
    ``+whiten`` mode, False (raw, the reference's) for ``xskill``, None (the encoder as
    trained) for the others."""
    if mode.endswith(WHITEN):
        return True
    return False if mode == "xskill" else None
