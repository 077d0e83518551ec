"""Which models the service loads, and loading them.

Models come by path (``encoder_run``, ``policy_run``) or from the ``manifest.json`` that
``rhyme reproduce`` writes (``training.manifest.Manifest``: its format and how relative
paths resolve), with a ``demonstrator`` and a ``mode`` (default ``rhyme-ot``) picking the
entries; an explicit path wins over the manifest's. The models themselves load through the
inference runners, ``training.encoder.runner.EncoderRunner`` and
``training.policy.runner.PolicyRunner``; torch is imported only when one is loaded.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from server.settings import MODES, Settings
from training.manifest import Manifest, ManifestError

if TYPE_CHECKING:  # torch-heavy: imported when a model is loaded
    from training.encoder.runner import EncoderRunner
    from training.policy.runner import PolicyRunner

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


def resolve_models(settings: Settings) -> ModelPaths:
    """The runs to load, from explicit paths and/or the manifest; raises ``ModelConfigError``."""
    encoder, policy, store = settings.encoder_run, settings.policy_run, None
    demonstrator, mode = settings.demonstrator, None
    if settings.manifest is not None:
        try:
            manifest = Manifest.load(settings.manifest)
            if not demonstrator:
                raise ModelConfigError(
                    f"--manifest needs --demonstrator (one of {sorted(manifest.encoders)})"
                )
            if settings.mode not in MODES:
                raise ModelConfigError(f"unknown mode {settings.mode!r}; modes are {list(MODES)}")
            mode = settings.mode
            encoder = encoder or manifest.encoder(demonstrator, mode)
            policy = policy or manifest.policy(demonstrator, mode)
            store = manifest.store(demonstrator)
        except ManifestError as exc:
            raise ModelConfigError(str(exc)) from None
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
    """phi (an ``EncoderRunner``) and whose videos it serves; ``embed`` is thread-safe."""

    runner: EncoderRunner
    demonstrator: str | None = None

    @property
    def run(self) -> Path:
        return self.runner.path

    @property
    def dim(self) -> int:
        return self.runner.dim

    @property
    def image_size(self) -> int:
        return self.runner.image_size

    @property
    def embodiments(self) -> list[str] | None:
        """Whose videos it can embed (None: anyone; set for an encoder that whitens per embodiment)."""
        return self.runner.embodiments

    def recorder(self, embodiment: str | None = None) -> str:
        """Who recorded an upload: ``embodiment`` if given, else the demonstrator served."""
        return embodiment or self.demonstrator or self.runner.demonstrator or "robot"

    def embed(self, frames: np.ndarray, embodiment: str | None = None) -> np.ndarray:
        """phi of a video recorded by ``embodiment`` (default: the demonstrator served)."""
        return self.runner.embed(frames, self.recorder(embodiment))

    def describe(self) -> dict[str, Any]:
        return {
            "path": str(self.run),
            "step": self.runner.step,
            "dim": self.dim,
            "image_size": self.image_size,
            "demonstrator": self.demonstrator,
            "whitened_for": self.embodiments,
        }


@dataclass
class LoadedPolicy:
    """A ``PolicyRunner`` and where it came from."""

    runner: PolicyRunner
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
        cfg, meta = self.runner.cfg, self.runner.meta or {}
        return {
            "path": str(self.run),
            "step": int(self.runner.step),
            "mode": self.mode,
            "demonstrator": self.demonstrator,
            "head": cfg.head,
            "trained_with_encoder": meta.get("encoder"),
            "trained_with_encoder_step": meta.get("encoder_step"),
            "trained_with_encoder_digest": meta.get("encoder_digest"),
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "obs_horizon": int(cfg.obs_horizon),
            "action_horizon": int(cfg.action_horizon),
            "emb_dim": int(cfg.emb_dim),
        }


def load_models(
    paths: ModelPaths, inference_steps: int | None = None
) -> tuple[LoadedEncoder | None, LoadedPolicy | None]:
    """Load what ``paths`` names; a policy needs an encoder of its embedding size."""
    encoder = policy = None
    if paths.encoder_run is not None:
        from training.encoder.runner import EncoderRunner

        try:
            phi = EncoderRunner.load(paths.encoder_run)
        except FileNotFoundError as exc:
            raise ModelConfigError(f"cannot load the encoder: {exc}") from None
        encoder = LoadedEncoder(phi, paths.demonstrator or phi.demonstrator)
    if paths.policy_run is not None:
        if encoder is None:
            raise ModelConfigError("a policy needs an encoder to embed prompt videos: add --encoder RUN")
        from training.policy.runner import PolicyRunner

        try:
            from training.policy.runner import Execution

            runner = PolicyRunner.load(paths.policy_run, execution=Execution(inference_steps=inference_steps))
        except (FileNotFoundError, ValueError) as exc:
            raise ModelConfigError(f"cannot load the policy: {exc}") from None
        meta = runner.meta or {}
        # By path, the run itself says what it is (its mode and demonstrator).
        mode = paths.mode or runner.cfg.mode
        demonstrator = paths.demonstrator or meta.get("demonstrator")
        policy = LoadedPolicy(runner, paths.policy_run, mode, demonstrator)
        from training.encoder.identity import EncoderMismatch, check_trained_on

        try:
            check_trained_on(meta, paths.encoder_run, paths.policy_run)
        except EncoderMismatch as exc:
            raise ModelConfigError(str(exc)) from None
        trained = meta.get("encoder")
        # Without a recorded digest (a policy trained before it existed) the path is all there is.
        if (
            not meta.get("encoder_digest")
            and trained
            and Path(trained).resolve() != Path(paths.encoder_run).resolve()
        ):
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
