"""Closed-loop ``/act`` sessions: a policy session per caller, an idle TTL, one step at a time.

Each session holds the policy's own session object (prompt embeddings and observation
history). ``use`` hands it out under the session's lock, so concurrent steps on one
session run in order and never interleave their history updates. Expired sessions are
swept on every call; their ids are remembered for a while so a late caller learns that
the session *expired* rather than that it never existed.

Hand-written rather than a TTL cache (``cachetools.TTLCache``): the TTL here is an *idle*
time refreshed by every step, a session in the middle of a step must not expire under its
caller, and an expired id must still be told apart from an unknown one; a TTL cache evicts
on its own clock with no hook for any of the three.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from fastapi import HTTPException

REMEMBERED_ENDED = 1024  # ended session ids kept for the 404 message


@dataclass
class Session:
    session_id: str
    policy_session: Any
    ttl_s: float
    prompt_frames: int
    owner: str = ""  # the client that opened it (server.routes.act: its address)
    last_used: float = field(default_factory=time.monotonic)
    steps: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def expires_in(self, now: float) -> float:
        return self.last_used + self.ttl_s - now


class SessionManager:
    def __init__(
        self,
        ttl_s: float,
        max_sessions: int,
        max_per_client: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.ttl_s = float(ttl_s)
        self.max_sessions = int(max_sessions)
        self.max_per_client = int(max_per_client) if max_per_client is not None else self.max_sessions
        self._clock = clock
        self._sessions: dict[str, Session] = {}
        self._ended: OrderedDict[str, str] = OrderedDict()  # id -> "expired" | "deleted"
        self._lock = threading.Lock()

    def __len__(self) -> int:
        with self._lock:
            self._sweep()
            return len(self._sessions)

    def _forget(self, session_id: str, why: str) -> None:
        self._sessions.pop(session_id, None)
        self._ended[session_id] = why
        while len(self._ended) > REMEMBERED_ENDED:
            self._ended.popitem(last=False)

    def _sweep(self) -> None:
        now = self._clock()
        for s in list(self._sessions.values()):
            # A session in the middle of a step is busy, not idle.
            if s.expires_in(now) <= 0 and not s.lock.locked():
                self._forget(s.session_id, "expired")

    def _missing(self, session_id: str) -> HTTPException:
        why = self._ended.get(session_id)
        if why == "expired":
            msg = f"session {session_id!r} expired after {self.ttl_s:g} s idle; create a new one"
        elif why == "deleted":
            msg = f"session {session_id!r} was deleted"
        else:
            msg = f"no session {session_id!r} (unknown id); create one with POST /act/sessions"
        return HTTPException(status_code=404, detail=msg)

    def create(self, policy_session: Any, prompt_frames: int, owner: str = "") -> Session:
        with self._lock:
            self._sweep()
            mine = sum(s.owner == owner for s in self._sessions.values())
            if mine >= self.max_per_client:
                raise HTTPException(
                    status_code=429,
                    detail=f"this client has {mine} sessions open (the per-client limit); DELETE "
                    f"finished ones or let them expire ({self.ttl_s:g} s idle)",
                )
            if len(self._sessions) >= self.max_sessions:
                raise HTTPException(
                    status_code=429,
                    detail=f"{len(self._sessions)} sessions are open (the limit); DELETE finished ones "
                    f"or let them expire ({self.ttl_s:g} s idle)",
                )
            sid = secrets.token_hex(16)
            s = Session(sid, policy_session, self.ttl_s, prompt_frames, owner, last_used=self._clock())
            self._sessions[sid] = s
            return s

    @contextmanager
    def use(self, session_id: str) -> Iterator[Session]:
        """The session, held exclusively (blocks while another step on it runs)."""
        with self._lock:
            self._sweep()
            s = self._sessions.get(session_id)
            if s is None:
                raise self._missing(session_id)
        with s.lock:
            if self._sessions.get(session_id) is not s:  # deleted while we waited
                raise self._missing(session_id)
            try:
                yield s
            finally:
                s.last_used = self._clock()

    def delete(self, session_id: str) -> Session:
        with self._lock:
            self._sweep()
            s = self._sessions.get(session_id)
            if s is None:
                raise self._missing(session_id)
            self._forget(session_id, "deleted")
            return s

    def expires_at(self, s: Session) -> float:
        """Unix time at which the session expires if left idle."""
        return time.time() + s.expires_in(self._clock())
