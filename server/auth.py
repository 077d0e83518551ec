"""Bearer-token policy (when ``RHYME_API_TOKEN`` / ``Settings.api_token`` is set).

With a token, ``require_token`` guards everything that writes, opens state or can cost
seconds of CPU: ``POST/DELETE /clips...``, ``POST /imagine``, ``POST /act`` and every
``/act/sessions`` route. Open to all: ``GET /healthz`` (model paths reduced to their
names for a caller without the token), ``GET /metrics``, ``GET /clips/{id}``, the rollout
videos (by their unguessable ids) and the docs. Without a token every route is open:
bind to loopback, or set one. docs/SECURITY.md has the whole policy.
"""

from __future__ import annotations

import hmac

from fastapi import HTTPException, Request


def _given(request: Request) -> str | None:
    scheme, _, given = (request.headers.get("authorization") or "").partition(" ")
    return given.strip() if scheme.lower() == "bearer" else None


def is_authorized(request: Request) -> bool:
    """True when no token is configured or the request carries it (compared in constant time)."""
    token = request.app.state.rhyme.settings.api_token
    if not token:
        return True
    given = _given(request)
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


def require_token(request: Request) -> None:
    """Dependency: 401 without a bearer token, 403 with a wrong one; no-op when no token is set."""
    if is_authorized(request):
        return
    if not request.headers.get("authorization"):
        raise HTTPException(
            status_code=401,
            detail="this endpoint needs 'Authorization: Bearer <token>' (the server has RHYME_API_TOKEN set)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    raise HTTPException(status_code=403, detail="the bearer token is not valid for this server")
