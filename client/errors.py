"""SDK errors: the server's answer (status + ``detail``) or no answer at all."""

from __future__ import annotations

from typing import Any


class RhymeError(Exception):
    """Base class of the SDK's errors."""


class RhymeAPIError(RhymeError):
    """The service answered with a 4xx/5xx; ``detail`` is its own explanation (text or a list)."""

    def __init__(self, status: int, detail: Any, method: str = "", url: str = "") -> None:
        self.status = status
        self.detail = detail
        self.method = method
        self.url = url
        super().__init__(f"HTTP {status} from {method} {url}: {format_detail(detail)}")


class RhymeConnectionError(RhymeError):
    """The service could not be reached (after the retries)."""


def format_detail(detail: Any) -> str:
    """One line from a ``detail``; validation errors are listed as ``loc: msg``."""
    if isinstance(detail, list):
        parts = []
        for item in detail:
            if isinstance(item, dict):
                loc = ".".join(str(x) for x in item.get("loc", []))
                parts.append(f"{loc}: {item.get('msg', '')}" if loc else str(item.get("msg", "")))
            else:
                parts.append(str(item))
        return "; ".join(parts)
    return str(detail)
