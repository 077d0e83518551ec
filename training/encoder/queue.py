"""SwAV's embedding queue (``queue_size``): more rows for the balanced assignment than one batch."""

from __future__ import annotations

import torch


class EmbeddingQueues:
    """SwAV's queue, one per balancing group: the newest ``size`` detached embeddings of each.

    Not checkpointed: a resumed run refills it within ``size / batch`` steps.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self.items: list[torch.Tensor] = []

    def push(self, groups: list[torch.Tensor]) -> None:
        if self.size <= 0:
            return
        if not self.items:
            self.items = [g[:0] for g in groups]
        self.items = [torch.cat([g, q])[: self.size] for g, q in zip(groups, self.items, strict=True)]

    def read(self, groups: int) -> list[torch.Tensor | None] | None:
        """The queues once full (None before, or without a queue)."""
        if self.size <= 0 or len(self.items) != groups or any(len(q) < self.size for q in self.items):
            return None
        return list(self.items)
