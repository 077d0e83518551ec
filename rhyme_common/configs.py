"""One base for the project's frozen dataclass configs and one way to look up their presets.

``DatasetPreset`` (sim), ``EncoderConfig``, ``PolicyConfig`` and ``ReproduceConfig``
(training) all derive from ``Config``: JSON round trips (lists come back as tuples),
``replace`` that refuses unknown keys, and ``preset(PRESETS, name, **overrides)`` where an
override of None means "the preset's value". It lives in ``rhyme_common``, below every
config's owner; it needs neither MuJoCo nor torch.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Self, TypeVar


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


class Config:
    """Mixin for ``@dataclass(frozen=True)`` configs; ``what`` names the kind in error messages."""

    what: ClassVar[str] = "config"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def field_names(cls) -> set[str]:
        return {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]

    @classmethod
    def _check_keys(cls, keys: Any) -> None:
        unknown = set(keys) - cls.field_names()
        if unknown:
            raise ValueError(f"unknown {cls.what} keys: {sorted(unknown)}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        cls._check_keys(data)
        return cls(**{k: _tuples(v) for k, v in data.items()})

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Self:
        return cls.from_dict(json.loads(Path(path).read_text()))

    def replace(self, **changes: Any) -> Self:
        """A copy with ``changes`` (validated by ``__post_init__`` like any new config)."""
        self._check_keys(changes)
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


C = TypeVar("C", bound=Config)


def preset(presets: Mapping[str, C], name: str, **overrides: Any) -> C:
    """A copy of ``presets[name]`` with the non-None ``overrides`` applied."""
    if name not in presets:
        kind = next(iter(presets.values())).what if presets else "config"
        raise ValueError(f"unknown preset {name!r} for the {kind}; choose one of {list(presets)}")
    return presets[name].replace(**{k: v for k, v in overrides.items() if v is not None})
