"""Which models the service loads, and loading them.

Models come by path (``encoder_run``, ``policy_run``) or from the ``manifest.json`` that
``rhyme reproduce`` writes::

    {"data": DIR, "encoders": {demonstrator: RUN}, "stores": {demonstrator: STORE},
     "policies": {demonstrator: {mode: RUN}}}

with a ``demonstrator`` and a ``mode`` (default ``rhyme-ot``) picking the entries; an
explicit path wins over the manifest's. Relative manifest paths are read against the
manifest's folder first, then the working directory (whichever exists).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from server.settings import MODES, Settings

log = logging.getLogger("rhyme.server")


class ModelConfigError(ValueError):
    """The models asked for cannot be found or do not fit together (a startup error)."""


@dataclass(frozen=True)
class ModelPaths:
    encoder_run: Path | None = None
    policy_run: Path | None = None
    store_dir: Path | None = None  # the manifest's play store for the demonstrator
    demonstrator: str | None = None
    mode: str | None = None
    manifest: Path | None = None


def _resolve(manifest: Path, value: str, what: str) -> Path:
    path = Path(value)
    candidates = [path] if path.is_absolute() else [manifest.parent / path, Path.cwd() / path]
    for c in candidates:
        if c.exists():
            return c
    tried = ", ".join(str(c) for c in candidates)
    raise ModelConfigError(f"{manifest}: the {what} {value!r} does not exist (looked at {tried})")


def _entry(table: Any, key: str, manifest: Path, what: str) -> str:
    if not isinstance(table, dict) or key not in table:
        known = sorted(table) if isinstance(table, dict) else []
        raise ModelConfigError(f"{manifest}: no {what} for {key!r}; it has {known}")
    return table[key]


def resolve_models(settings: Settings) -> ModelPaths:
    """The runs to load, from explicit paths and/or the manifest; raises ``ModelConfigError``."""
    encoder, policy, store = settings.encoder_run, settings.policy_run, None
    demonstrator, mode = settings.demonstrator, None
    if settings.manifest is not None:
        manifest = Path(settings.manifest)
        if not manifest.is_file():
            raise ModelConfigError(f"manifest {manifest} does not exist (write one with `rhyme reproduce`)")
        try:
            doc = json.loads(manifest.read_text())
        except json.JSONDecodeError as exc:
            raise ModelConfigError(f"manifest {manifest} is not valid JSON: {exc}") from None
        if not demonstrator:
            known = sorted(doc.get("encoders", {}))
            raise ModelConfigError(f"--manifest needs --demonstrator (one of {known})")
        if settings.mode not in MODES:
            raise ModelConfigError(f"unknown mode {settings.mode!r}; modes are {list(MODES)}")
        mode = settings.mode
        if encoder is None:
            encoder = _resolve(
                manifest, _entry(doc.get("encoders"), demonstrator, manifest, "encoder"), "encoder"
            )
        if policy is None:
            by_mode = _entry(doc.get("policies"), demonstrator, manifest, "policies")
            policy = _resolve(manifest, _entry(by_mode, mode, manifest, f"{demonstrator} policy"), "policy")
        stores = doc.get("stores") or {}
        if demonstrator in stores:
            store = _resolve(manifest, stores[demonstrator], "store")
    for what, path in (("encoder", encoder), ("policy", policy)):
        if path is not None and not Path(path).is_dir():
            raise ModelConfigError(f"the {what} run {path} is not a directory")
    return ModelPaths(
        encoder_run=Path(encoder) if encoder else None,
        policy_run=Path(policy) if policy else None,
        store_dir=store,
        demonstrator=demonstrator,
        mode=mode,
        manifest=settings.manifest,
    )


@dataclass
class LoadedEncoder:
    """phi in eval mode; ``embed`` is safe to call from several threads."""

    model: Any
    cfg: Any
    step: int
    run: Path
    demonstrator: str | None = None

    @property
    def dim(self) -> int:
        return int(self.cfg.dim)

    @property
    def image_size(self) -> int:
        return int(self.cfg.resize)  # frames are resized to this, then centre-cropped by phi

    def embed(self, frames: np.ndarray) -> np.ndarray:
        from training.encoder.embed import embed_video

        return embed_video(self.model, frames)

    def describe(self) -> dict[str, Any]:
        return {
            "path": str(self.run),
            "step": self.step,
            "dim": self.dim,
            "image_size": self.image_size,
            "demonstrator": self.demonstrator,
        }


@dataclass
class LoadedPolicy:
    """A ``training.policy.runner.PolicyRunner`` and where it came from."""

    runner: Any
    run: Path
    mode: str | None = None
    demonstrator: str | None = None

    @property
    def obs_dim(self) -> int:
        return int(self.runner.cfg.obs_dim)

    @property
    def action_dim(self) -> int:
        return int(self.runner.cfg.action_dim)

    def describe(self) -> dict[str, Any]:
        cfg = self.runner.cfg
        step = getattr(self.runner, "step", None)
        meta = getattr(self.runner, "meta", None) or {}
        return {
            "path": str(self.run),
            "step": int(step) if step is not None else None,
            "mode": self.mode,
            "demonstrator": self.demonstrator,
            "head": getattr(cfg, "head", None),
            "trained_with_encoder": meta.get("encoder"),
            "trained_with_encoder_step": meta.get("encoder_step"),
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "obs_horizon": int(cfg.obs_horizon),
            "action_horizon": int(cfg.action_horizon),
            "emb_dim": int(cfg.emb_dim),
        }


def _run_config(run: Path) -> dict[str, Any]:
    try:
        return json.loads((Path(run) / "config.json").read_text())
    except (OSError, ValueError):
        return {}


def load_models(
    paths: ModelPaths, inference_steps: int | None = None
) -> tuple[LoadedEncoder | None, LoadedPolicy | None]:
    """Load what ``paths`` names; a policy needs an encoder of its embedding size."""
    encoder = policy = None
    if paths.encoder_run is not None:
        from training.encoder.trainer import load_encoder

        try:
            model, cfg, step = load_encoder(paths.encoder_run)
        except FileNotFoundError as exc:
            raise ModelConfigError(f"cannot load the encoder: {exc}") from None
        demonstrator = paths.demonstrator or _run_config(paths.encoder_run).get("demonstrator")
        encoder = LoadedEncoder(model, cfg, step, paths.encoder_run, demonstrator)
    if paths.policy_run is not None:
        if encoder is None:
            raise ModelConfigError("a policy needs an encoder to embed prompt videos: add --encoder RUN")
        from training.policy.runner import PolicyRunner

        try:
            runner = PolicyRunner.load(paths.policy_run, inference_steps=inference_steps)
        except (FileNotFoundError, ValueError) as exc:
            raise ModelConfigError(f"cannot load the policy: {exc}") from None
        meta = getattr(runner, "meta", None) or {}
        # By path, the run itself says what it is (its mode and demonstrator).
        mode = paths.mode or getattr(runner.cfg, "mode", None)
        demonstrator = paths.demonstrator or meta.get("demonstrator")
        policy = LoadedPolicy(runner, paths.policy_run, mode, demonstrator)
        trained = meta.get("encoder")
        if trained and Path(trained).resolve() != Path(paths.encoder_run).resolve():
            log.warning(
                "policy %s was trained on encoder %s; serving with %s",
                paths.policy_run,
                trained,
                paths.encoder_run,
            )
        if int(runner.cfg.emb_dim) != encoder.dim:
            raise ModelConfigError(
                f"the policy {paths.policy_run} takes {runner.cfg.emb_dim}-dim prompts but the encoder "
                f"{paths.encoder_run} makes {encoder.dim}-dim embeddings"
            )
    return encoder, policy
