"""Bearer-token check for write endpoints (when ``RHYME_API_TOKEN`` / ``Settings.api_token`` is set)."""

from __future__ import annotations

import hmac

from fastapi import HTTPException, Request


def require_write_token(request: Request) -> None:
    """Dependency for writes: 401 without a bearer token, 403 with a wrong one; no-op when no token is set."""
    token = request.app.state.rhyme.settings.api_token
    if not token:
        return
    header = request.headers.get("authorization")
    if not header:
        raise HTTPException(
            status_code=401,
            detail="this endpoint needs 'Authorization: Bearer <token>' (the server has RHYME_API_TOKEN set)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), token.encode()):
        raise HTTPException(status_code=403, detail="the bearer token is not valid for this server")
