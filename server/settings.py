"""Service settings: one dataclass, filled from arguments and ``RHYME_*`` environment variables.

Later additions (an encoder or policy checkpoint to load) become fields here, so
``create_app(settings)`` stays the single entry point.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

MB = 1024 * 1024


def _env(name: str) -> str | None:
    value = os.environ.get(name)
    return value if value not in (None, "") else None


@dataclass(frozen=True)
class Settings:
    store_dir: Path = Path("stores/default")
    dim: int | None = None  # fixed at store creation; None = set by the first clip
    frames_per_clip: int = 30  # resampled length clips are scored at (a store property)
    max_body_bytes: int = 64 * MB  # larger request bodies get 413
    max_batch_clips: int = 10_000  # clips per POST /clips/batch
    api_token: str | None = field(default=None, repr=False)  # writes need "Authorization: Bearer <token>"
    reg: float = 0.05  # default Sinkhorn regularisation (a request may override it)
    tol: float = 1e-6  # Sinkhorn marginal tolerance
    approx_candidates: int = 64  # candidates per segment when exact=false
    audit_rate: float = 0.0  # share of approximate queries re-run exactly to measure recall
    encoder_checkpoint: Path | None = None  # reserved: video upload variants
    policy_checkpoint: Path | None = None  # reserved: /act

    @classmethod
    def from_env(cls, **overrides: object) -> Settings:
        """Defaults, then ``RHYME_<FIELD>`` variables (``RHYME_API_TOKEN``, ``RHYME_MAX_BODY_BYTES``...), then overrides."""
        values: dict[str, object] = {}
        for f in fields(cls):
            raw = _env(f"RHYME_{f.name.upper()}")
            if raw is None:
                continue
            kind = str(f.type)
            if "int" in kind:
                values[f.name] = int(raw)
            elif "float" in kind:
                values[f.name] = float(raw)
            elif "Path" in kind:
                values[f.name] = Path(raw)
            else:
                values[f.name] = raw
        values.update({k: v for k, v in overrides.items() if v is not None})
        if "store_dir" in values:
            values["store_dir"] = Path(str(values["store_dir"]))
        return replace(cls(), **values)
