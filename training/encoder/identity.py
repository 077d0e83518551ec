"""Which weights an encoder run holds, so a policy is only ever paired with the encoder it learnt on.

A policy's prompts and skill targets are points in one encoder's embedding space. An encoder
run retrained in place (the same folder, new weights) makes the same path name another space,
and a policy loaded beside it would act on embeddings it never saw, with no error. So the policy
trainer records ``encoder_digest`` of the run it trains on in the policy's ``meta``, and
evaluation, the service and a resumed policy run compare it with what the run holds now
(``check_trained_on``).

The digest is the first ``DIGEST_CHARS`` hex digits of SHA-256 over the bytes of the run's
latest checkpoint file: a view of a run (``views.py``) shares its checkpoints and so its digest.
Policies trained before the digest existed carry none and are not checked.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from training.runs import latest_checkpoint

DIGEST_CHARS = 16


class EncoderMismatch(ValueError):
    """A policy was trained on other encoder weights than the run it is now given holds."""


def encoder_digest(run: str | Path) -> str:
    """The digest of ``run``'s latest checkpoint (module docstring)."""
    path = latest_checkpoint(run)
    if path is None:
        raise FileNotFoundError(f"{run}: no encoder checkpoints")
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()[:DIGEST_CHARS]


def check_trained_on(meta: dict[str, Any], encoder_run: str | Path, policy: str | Path) -> None:
    """Refuse ``encoder_run`` unless it holds the weights the policy (``meta``, its run's metadata)
    was trained on; a policy without a recorded digest passes."""
    wanted = meta.get("encoder_digest")
    if not wanted:
        return
    held = encoder_digest(encoder_run)
    if held == wanted:
        return
    trained = meta.get("encoder", "?")
    raise EncoderMismatch(
        f"the policy {policy} was trained on the encoder {trained} at step {meta.get('encoder_step', '?')} "
        f"(weights {wanted}), but {encoder_run} now holds other weights ({held}): its prompts would be "
        "embedded in a space the policy never saw. Give the encoder it was trained on, or retrain the "
        f"policy on this one (`rhyme policy train ... --encoder {encoder_run}`)"
    )
