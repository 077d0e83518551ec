"""Another view of a trained encoder: the same weights, whitened per embodiment or not.

Per-embodiment whitening (``whitening.py``) is applied after phi, so one trained encoder
serves both the paper's raw embeddings and our whitened ones. A *view* is a run directory
that shares the base run's checkpoints (a relative symlink) and carries its own
``config.json`` (``whiten`` set as asked), embedding caches and whitening statistics::

    VIEW/config.json      the base run's, with "whiten" set as asked
    VIEW/run.json         the base run's, with "view_of" set
    VIEW/checkpoints  ->  BASE/checkpoints
    VIEW/whitening/       fitted on the dataset's unlabelled robot and play videos (whiten on)
    VIEW/embeddings/      its own caches

Everything that loads an encoder (embedding, evaluation, the policy trainer, the service)
reads a view as a run; whether it whitens comes from ``config.json``
(``embed.run_whitens``). ``rhyme reproduce`` trains each demonstrator's encoder once and
gives the ``xskill`` row (the paper's XSkill: raw embeddings) and the ``xskill+whiten`` row
the views they need.
"""

from __future__ import annotations

import os
from pathlib import Path

from training.runs import CHECKPOINTS, RunDir


def encoder_view(base: str | Path, out: str | Path, whiten: bool, data: str | Path | None = None) -> Path:
    """Make (or check) the view of ``base`` at ``out``; returns ``out``.

    ``out`` may already hold this view (a resumed run): kept as is. A folder there that is
    another view, or not a view, raises ``ValueError``. With ``whiten`` and ``data`` (the
    dataset of the base run's training videos) the whitening statistics of the robot and the
    base run's demonstrator are fitted here, on their unlabelled videos; without ``data``,
    by the first embedding of a dataset (``embed.run_whitening``).
    """
    base, out = Path(base), Path(out)
    source = RunDir(base)
    if not source.has_config() or not source.checkpoints.is_dir():
        raise FileNotFoundError(f"{base} is not a trained encoder run (no config.json or {CHECKPOINTS}/)")
    config, meta = source.config_dict(), source.meta()
    if meta.get("view_of"):  # a view of a view is a view of its base
        base = Path(meta["view_of"])
    wanted = {**config, "whiten": bool(whiten), "align": bool(config.get("align")) and whiten}
    if out.exists():
        existing = RunDir(out)
        if not existing.has_config() or existing.meta().get("view_of") != str(base):
            raise ValueError(f"{out} exists and is not a view of {base}: give another path or delete it")
        if existing.config_dict().get("whiten") != wanted["whiten"]:
            raise ValueError(f"{out} is a view of {base} with whiten={not whiten}: delete it to remake it")
        return out
    out.mkdir(parents=True)
    os.symlink(os.path.relpath(base.resolve() / CHECKPOINTS, out.resolve()), out / CHECKPOINTS)
    RunDir(out).write(wanted, {**meta, "view_of": str(base)})
    if whiten and data is not None:
        from training.encoder.embed import run_whitening

        demo = meta.get("demonstrator")
        run_whitening(out, data, ["robot", *([demo] if demo else [])])
    return out


def view_path(base: str | Path, whiten: bool) -> Path:
    """Where ``rhyme reproduce`` keeps a view of ``base``: beside it, ``<base>+whiten`` or ``<base>+raw``."""
    base = Path(base)
    return base.with_name(f"{base.name}{'+whiten' if whiten else '+raw'}")
