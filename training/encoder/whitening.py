r"""Per-embodiment whitening of phi's embeddings, fitted without pairs.

The robot's and a demonstrator's embeddings of the same scene differ by more than their
content: each embodiment's cloud has its own mean and its own covariance (the arm fills a
quarter of a robot frame, a sphere a few pixels). An affine map per embodiment that takes
each cloud to zero mean and identity covariance (ZCA whitening) removes those first two
moments, and only what the clouds share is left to compare:

.. math::
    \tilde z = \frac{W_e (z - \mu_e)}{\lVert W_e (z - \mu_e) \rVert}, \qquad
    W_e = \big( (1 - \lambda) \Sigma_e + \lambda \bar\sigma^2_e I \big)^{-1/2}

with :math:`\mu_e, \Sigma_e` the mean and covariance of embodiment :math:`e`'s embeddings
over its own unlabelled training videos, :math:`\bar\sigma^2_e = \mathrm{tr}\,\Sigma_e / D`, and
the shrinkage :math:`\lambda` keeping the inverse square root well conditioned (the
embeddings live near a low-dimensional set). ZCA, rather than PCA whitening, is the
symmetric root, the whitening map closest to the identity, so each coordinate keeps its
meaning. The result is renormalised to unit rows, as everything downstream (OT and TCC
costs, the certified bounds) expects.

Measured on the ``small`` encoders (docs/BENCHMARKS.md): OT top-1 sphere-easy 0.708 ->
0.779, sphere-medium 0.511 -> 0.726; centring alone (no covariance) lowered sphere-easy to
0.673. It is not in the reference implementation: ``EncoderConfig.whiten`` switches it on,
the ``small`` and ``tiny`` presets do, ``paper`` does not.

Whitened clouds still differ by a rotation, which the moments cannot fix; with
``EncoderConfig.align`` each demonstrator also gets ``Q_e`` (``alignment.py``), applied as
:math:`\tilde z \to Q_e \tilde z`, and the file keeps the robot's descriptors it was fitted
against (``anchor``) so that a new embodiment can be rotated later.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rhyme_common.atomic import atomic_path

DEFAULT_SHRINKAGE = 0.03  # EncoderConfig.whiten_shrinkage (measured: docs/BENCHMARKS.md)
# Fewer frames than this per embodiment leave a 256 x 256 covariance too poorly estimated.
MIN_FRAMES = 16


class UnknownEmbodiment(KeyError):
    """Whitening asked for an embodiment it was not fitted on."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown embodiment"


@dataclass(frozen=True)
class EmbodimentWhitening:
    """One ``(mean [D], W [D, D])`` per embodiment name ("robot", "sphere-easy", ...)."""

    means: Mapping[str, np.ndarray]
    transforms: Mapping[str, np.ndarray]
    shrinkage: float = DEFAULT_SHRINKAGE
    frames: Mapping[str, int] | None = None  # frames each embodiment was fitted on
    # Rotations onto the robot's whitened cloud (``alignment.py``): ``{name: Q [D, D]}``, applied
    # as ``y -> Q y`` after whitening; an embodiment without one (the robot) is not rotated.
    rotations: Mapping[str, np.ndarray] | None = None
    # The robot's whitened window descriptors ``[N, D]`` the rotations were fitted against, kept
    # so that a new embodiment's rotation can be fitted without the robot's videos.
    anchor: np.ndarray | None = None

    @property
    def embodiments(self) -> list[str]:
        return sorted(self.means)

    @property
    def dim(self) -> int:
        return int(next(iter(self.means.values())).shape[0])

    def apply(self, z: np.ndarray, embodiment: str) -> np.ndarray:
        """Whitened unit rows ``[..., D]`` (float32) of ``z`` recorded by ``embodiment``."""
        if embodiment not in self.means:
            raise UnknownEmbodiment(
                f"no whitening for embodiment {embodiment!r}; fitted on {', '.join(self.embodiments)}"
            )
        z = np.asarray(z, dtype=np.float64)
        if z.shape[-1] != self.dim:
            raise ValueError(f"embeddings have dimension {z.shape[-1]}, whitening expects {self.dim}")
        out = (z - self.means[embodiment]) @ self.transforms[embodiment]  # W is symmetric
        rotation = (self.rotations or {}).get(embodiment)
        if rotation is not None:
            out = out @ rotation.T
        norms = np.linalg.norm(out, axis=-1, keepdims=True)
        return (out / np.maximum(norms, 1e-12)).astype(np.float32)

    def save(self, path: str | Path) -> Path:
        """Write an ``.npz`` (``mean/<e>``, ``transform/<e>``, ``meta``) atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {}
        for name in self.embodiments:
            arrays[f"mean/{name}"] = self.means[name]
            arrays[f"transform/{name}"] = self.transforms[name]
        for name, rotation in (self.rotations or {}).items():
            arrays[f"rotation/{name}"] = rotation
        if self.anchor is not None:
            arrays["anchor"] = self.anchor.astype(np.float32)
        meta = {"shrinkage": self.shrinkage, "frames": dict(self.frames or {})}
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        with atomic_path(path) as tmp, tmp.open("wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> EmbodimentWhitening:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(bytes(data["meta"]).decode())
            means = {k.split("/", 1)[1]: data[k] for k in data.files if k.startswith("mean/")}
            transforms = {k.split("/", 1)[1]: data[k] for k in data.files if k.startswith("transform/")}
            rotations = {k.split("/", 1)[1]: data[k] for k in data.files if k.startswith("rotation/")}
            anchor = data["anchor"] if "anchor" in data.files else None
        return cls(means, transforms, float(meta["shrinkage"]), meta.get("frames"), rotations or None, anchor)

    def with_rotations(self, rotations: Mapping[str, np.ndarray], anchor: np.ndarray) -> EmbodimentWhitening:
        """A copy that also rotates ``rotations``' embodiments, fitted against ``anchor``."""
        merged = {**(self.rotations or {}), **rotations}
        return EmbodimentWhitening(self.means, self.transforms, self.shrinkage, self.frames, merged, anchor)


def inverse_sqrt(cov: np.ndarray, shrinkage: float) -> np.ndarray:
    """``((1 - l) C + l tr(C)/D I)^(-1/2)``, symmetric (eigendecomposition; C is PSD)."""
    d = cov.shape[0]
    target = np.trace(cov) / d
    shrunk = (1.0 - shrinkage) * cov + shrinkage * max(target, 1e-12) * np.eye(d)
    values, vectors = np.linalg.eigh(shrunk)
    values = np.maximum(values, shrinkage * max(target, 1e-12))
    return (vectors / np.sqrt(values)) @ vectors.T


def fit_whitening(
    samples: Mapping[str, np.ndarray], shrinkage: float = DEFAULT_SHRINKAGE
) -> EmbodimentWhitening:
    """Fit one whitening per embodiment from its embeddings ``{name: [N, D]}`` (no pairs needed)."""
    if not samples:
        raise ValueError("whitening needs the embeddings of at least one embodiment")
    if not 0.0 < shrinkage < 1.0:
        raise ValueError(f"shrinkage must be in (0, 1), got {shrinkage}")
    means, transforms, frames = {}, {}, {}
    dims = set()
    for name, z in samples.items():
        z = np.asarray(z, dtype=np.float64)
        if z.ndim != 2 or len(z) < MIN_FRAMES:
            raise ValueError(
                f"{name}: whitening needs [N >= {MIN_FRAMES}, D] embeddings, got {list(z.shape)}"
            )
        if not np.isfinite(z).all():
            raise ValueError(f"{name}: embeddings contain NaN or inf")
        dims.add(z.shape[1])
        mu = z.mean(axis=0)
        centred = z - mu
        means[name] = mu
        transforms[name] = inverse_sqrt(centred.T @ centred / (len(z) - 1), shrinkage)
        frames[name] = len(z)
    if len(dims) != 1:
        raise ValueError(f"embodiments have different dimensions: {sorted(dims)}")
    return EmbodimentWhitening(means, transforms, float(shrinkage), frames)
