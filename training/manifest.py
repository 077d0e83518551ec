"""The manifest of a reproduction: which encoder, play store and policies belong together.

``rhyme reproduce`` writes ``RUN/manifest.json``; ``rhyme serve --manifest`` reads it::

    {"data": DIR, "encoders": {demonstrator: RUN}, "stores": {demonstrator: STORE},
     "policies": {demonstrator: {mode: RUN}},
     "policy_encoders": {demonstrator: {mode: RUN}}}

``policy_encoders`` names, for a mode whose policies were trained on another view of the
encoder (``training.encoder.views``: the ``xskill`` row on raw embeddings when the preset
whitens, ``xskill+whiten`` on whitened ones), the encoder run that serves it; a mode it does
not name is served by ``encoders[demonstrator]``.

Paths are written as given; a reader resolves relative ones against the manifest's folder
first, then the working directory (``Manifest.resolve``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path


class ManifestError(ValueError):
    """A manifest that is missing, not JSON, lacks an entry or names a path that does not exist."""


@dataclass
class Manifest:
    data: str = ""
    encoders: dict[str, str] = field(default_factory=dict)
    stores: dict[str, str] = field(default_factory=dict)
    policies: dict[str, dict[str, str]] = field(default_factory=dict)
    policy_encoders: dict[str, dict[str, str]] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)  # where it was read from

    def save(self, path: str | Path) -> None:
        doc = {k: v for k, v in asdict(self).items() if k != "path"}
        Path(path).write_text(json.dumps(doc, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Manifest:
        path = Path(path)
        if not path.is_file():
            raise ManifestError(f"manifest {path} does not exist (write one with `rhyme reproduce`)")
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ManifestError(f"manifest {path} is not valid JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise ManifestError(f"manifest {path} is not a JSON object")
        tables = {}
        for name in ("encoders", "stores", "policies", "policy_encoders"):
            table = doc.get(name)
            table = {} if table is None else table
            if not isinstance(table, dict):
                raise ManifestError(f"manifest {path}: {name!r} is not an object")
            tables[name] = table
        return cls(data=str(doc.get("data", "")), **tables, path=path)

    def encoder(self, demonstrator: str, mode: str | None = None) -> Path:
        """The encoder that serves ``demonstrator``'s policy of ``mode`` (default: its base encoder)."""
        view = self.policy_encoders.get(demonstrator)
        if mode is not None and isinstance(view, dict) and mode in view:
            return self.resolve(str(view[mode]), f"{demonstrator} {mode} encoder")
        return self.resolve(self._entry(self.encoders, demonstrator, "encoder"), "encoder")

    def store(self, demonstrator: str) -> Path | None:
        return self.resolve(self.stores[demonstrator], "store") if demonstrator in self.stores else None

    def policy(self, demonstrator: str, mode: str) -> Path:
        by_mode = self.policies.get(demonstrator)
        if not isinstance(by_mode, dict):
            raise ManifestError(
                f"{self.path}: no policies for {demonstrator!r}; it has {sorted(self.policies)}"
            )
        return self.resolve(self._entry(by_mode, mode, f"{demonstrator} policy"), "policy")

    def resolve(self, value: str, what: str) -> Path:
        """``value`` as an existing path: absolute, or against the manifest's folder, or the cwd."""
        given = Path(value)
        base = self.path.parent if self.path is not None else Path.cwd()
        candidates = [given] if given.is_absolute() else [base / given, Path.cwd() / given]
        for candidate in candidates:
            if candidate.exists():
                return candidate
        tried = ", ".join(str(c) for c in candidates)
        raise ManifestError(f"{self.path}: the {what} {value!r} does not exist (looked at {tried})")

    def _entry(self, table: object, key: str, what: str) -> str:
        if not isinstance(table, dict) or key not in table:
            known = sorted(table) if isinstance(table, dict) else []
            raise ManifestError(f"{self.path}: no {what} for {key!r}; it has {known}")
        return str(table[key])
