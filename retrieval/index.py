"""The in-memory search structures over a set of clips.

Each clip is held as its resampled copy (``frames_per_clip`` evenly spaced frames,
float32, unit rows) in one dense array ``[capacity, F, D]``, so full scans read
contiguous memory and candidate sets are a fancy-index away. The centroids of those
copies sit in an exact FAISS index (``IndexFlatL2`` under ``IndexIDMap2``) whose ids
are the dense slots; deleting a clip moves the last clip into its slot, so the
array stays dense. Once the index holds ``SKETCH_FIT_AT`` clips it also fits ``r``
orthonormal directions (the top principal directions of within-clip variation) and
keeps, per clip, its sorted projections on them and its centroid's projection: the
sliced lower bound of ``distances.bounds``, a cheap second filter before Sinkhorn.
Any orthonormal directions give a valid bound, so they are fitted once and kept. ``ClipStore`` keeps one of these in step with SQLite; benchmarks
and tests can build one straight from arrays.

Thread safety: ``lock`` is a readers-writer lock. ``add``/``remove`` take it for
writing; searches hold it for reading around everything that touches slots.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retrieval.distances import _kernels
from retrieval.distances.bounds import query_quantiles
from retrieval.errors import DimensionMismatch
from retrieval.knn import sq_l2_matrix, squared_norms
from retrieval.locks import ReadWriteLock
from retrieval.parallel import configure_native_threads
from retrieval.resample import resample_frames
from retrieval.rows import Rows


@dataclass(frozen=True)
class ClipInfo:
    """What a search answer reports about a clip (no embeddings)."""

    key: int  # stable integer key (the store's row id)
    clip_id: str
    n_frames: int  # frames as stored, before resampling
    task: str | None = None
    demonstrator: str | None = None  # who recorded the clip, e.g. "sphere-easy"

    @property
    def embodiment(self) -> str | None:
        """Deprecated name of ``demonstrator``."""
        return self.demonstrator


# How the resampled clips are stored: float16 halves the largest array; distances and bounds
# are computed from the stored (rounded) rows, so search stays exact for what is stored.
STORAGES = {"float32": np.float32, "float16": np.float16}
SKETCH_FIT_AT = 512  # clips needed before the sliced-bound directions are fitted
SKETCH_DIRECTIONS = 32
_FIT_SAMPLE = 4096


class ClipIndex:
    def __init__(
        self,
        dim: int,
        frames_per_clip: int = 30,
        capacity: int = 1024,
        sketch_directions: int = SKETCH_DIRECTIONS,
        storage: str = "float32",
        directory: Path | None = None,
    ) -> None:
        import faiss

        configure_native_threads()  # searches run one per pool thread instead (see retrieval.parallel)
        if dim < 1 or frames_per_clip < 1:
            raise ValueError(f"dim and frames_per_clip must be positive, got {dim}, {frames_per_clip}")
        self.dim = int(dim)
        self.frames_per_clip = int(frames_per_clip)
        self.lock = ReadWriteLock()
        capacity = max(1, int(capacity))
        if storage not in STORAGES:
            raise ValueError(f"unknown storage {storage!r}; choose one of {list(STORAGES)}")
        self.storage = storage
        self.directory = Path(directory) if directory is not None else None
        self._clips = Rows(
            (self.frames_per_clip, self.dim), STORAGES[storage], capacity, self._file("clips.bin")
        )
        # mean_i |x_i|^2 - 1 of each stored clip: 0 up to rounding for float32, up to ~1e-3 for
        # float16; the bounds subtract it (distances.bounds), so they stay exact for stored rows.
        self._norm_excess = np.empty(capacity, dtype=np.float32)
        self.norm_excess_max = 0.0  # over every clip ever added (a safe upper bound after removals)
        self._centroids = np.empty((capacity, self.dim), dtype=np.float32)
        self._centroid_sq = np.empty(capacity, dtype=np.float32)  # |centroid|^2, for the batched scan
        self._infos: list[ClipInfo] = []
        self._slot_of: dict[int, int] = {}
        self._faiss = faiss.IndexIDMap2(faiss.IndexFlatL2(self.dim))
        self.sketch_directions = max(0, min(int(sketch_directions), self.dim))
        self.directions: np.ndarray | None = None  # [D, r] orthonormal, once fitted
        self._sketches: Rows | None = None  # sorted projections [cap, F, r], once fitted
        self._centroid_proj = np.empty((0, 0), dtype=np.float32)  # [cap, r]

    # -- building -------------------------------------------------------------------------

    @classmethod
    def from_arrays(
        cls,
        clips: np.ndarray,
        clip_ids: Sequence[str] | None = None,
        tasks: Sequence[str | None] | None = None,
        frames_per_clip: int | None = None,
        sketch_directions: int = SKETCH_DIRECTIONS,
    ) -> ClipIndex:
        """An index over ``clips [N, T, D]`` (unit rows); keys are 0..N-1, ids their strings."""
        n_clips, n_frames, dim = clips.shape
        index = cls(
            dim, frames_per_clip or n_frames, capacity=max(1, n_clips), sketch_directions=sketch_directions
        )
        infos = [
            ClipInfo(
                key=i,
                clip_id=clip_ids[i] if clip_ids is not None else str(i),
                n_frames=n_frames,
                task=None if tasks is None or tasks[i] is None else str(tasks[i]),
            )
            for i in range(n_clips)
        ]
        index.add(clips, infos)
        return index

    def reserve(self, capacity: int) -> None:
        with self.lock.write():
            self._grow_to(capacity)

    def _file(self, name: str) -> Path | None:
        return self.directory / name if self.directory is not None else None

    @property
    def capacity(self) -> int:
        return self._clips.capacity

    def _grow_to(self, capacity: int) -> None:
        if capacity <= self.capacity:
            return
        size = len(self._infos)
        self._clips.grow(capacity, keep=size)
        self._centroids = _grown(self._centroids, capacity, size)
        self._centroid_sq = _grown(self._centroid_sq, capacity, size)
        self._norm_excess = _grown(self._norm_excess, capacity, size)
        if self._sketches is not None:
            self._sketches.grow(capacity, keep=size)
            self._centroid_proj = _grown(self._centroid_proj, capacity, size)

    def _sketch(self, resampled: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        assert self.directions is not None
        proj = np.sort(np.asarray(resampled, dtype=np.float32) @ self.directions, axis=1)
        return proj.astype(np.float32), (centroids @ self.directions).astype(np.float32)

    def _fit_directions(self) -> None:
        """Top principal directions of within-clip variation, from a deterministic sample."""
        size = len(self._infos)
        if self.sketch_directions == 0 or size < SKETCH_FIT_AT:
            return
        step = max(1, size // _FIT_SAMPLE)
        sample = self.clip_rows(np.arange(0, size, step)).astype(np.float64)
        dev = (sample - sample.mean(axis=1, keepdims=True)).reshape(-1, self.dim)
        # Eigenvectors of the D x D scatter matrix: the principal directions, without an SVD of the sample.
        _, vecs = np.linalg.eigh(dev.T @ dev)
        vt = vecs[:, ::-1].T
        self.directions = np.ascontiguousarray(vt[: self.sketch_directions].T, dtype=np.float32)
        r = self.directions.shape[1]
        # In RAM even for an on-disk index: the sliced bound reads tens of thousands of rows per
        # segment, each a page fault through a map (3.84 KB per clip here, a quarter of a clip).
        self._sketches = Rows((self.frames_per_clip, r), np.float32, self.capacity)
        self._centroid_proj = np.empty((self.capacity, r), dtype=np.float32)
        for start in range(0, size, 8192):
            stop = min(size, start + 8192)
            sp, cp = self._sketch(self.clip_block(start, stop), self._centroids[start:stop])
            self._sketches.write(start, sp)
            self._centroid_proj[start:stop] = cp

    def prepare(self, embeddings: np.ndarray) -> np.ndarray:
        """The resampled copy this index scores with, for one checked clip ``[T, D]``."""
        if embeddings.shape[-1] != self.dim:
            raise DimensionMismatch(f"clip has dimension {embeddings.shape[-1]}, index holds {self.dim}")
        if len(embeddings) == self.frames_per_clip:
            return np.ascontiguousarray(embeddings, dtype=np.float32)
        return resample_frames(np.asarray(embeddings, dtype=np.float32), self.frames_per_clip)

    def add(self, clips: np.ndarray | Sequence[np.ndarray], infos: Sequence[ClipInfo]) -> None:
        """Add clips (unit rows): an array ``[B, T, D]`` or a list of ``[T_i, D]``; resampled here if needed."""
        if len(clips) != len(infos):
            raise ValueError(f"{len(clips)} clips but {len(infos)} ClipInfo records")
        if not infos:
            return
        if isinstance(clips, np.ndarray) and clips.shape[1:] == (self.frames_per_clip, self.dim):
            resampled = np.asarray(clips, dtype=np.float32)
        else:
            resampled = np.stack([self.prepare(np.asarray(c)) for c in clips])
        # What is stored is what every distance and bound is computed from (float16 rounds here).
        stored = resampled.astype(self._clips.dtype, copy=False).astype(np.float32, copy=False)
        centroids = stored.mean(axis=1, dtype=np.float64).astype(np.float32)
        excess = (
            np.einsum("bfd,bfd->b", stored, stored, dtype=np.float64) / self.frames_per_clip - 1.0
        ).astype(np.float32)
        with self.lock.write():
            for info in infos:
                if info.key in self._slot_of:
                    raise ValueError(f"key {info.key} is already in the index")
            size = len(self._infos)
            need = size + len(infos)
            if need > self.capacity:
                self._grow_to(max(need, int(self.capacity * 1.5) + 1))
            self._clips.write(size, stored)
            self._centroids[size:need] = centroids
            self._centroid_sq[size:need] = squared_norms(centroids)
            self._norm_excess[size:need] = excess
            self.norm_excess_max = max(self.norm_excess_max, float(excess.max()))
            self._faiss.add_with_ids(centroids, np.arange(size, need, dtype=np.int64))
            if self._sketches is not None:
                sp, cp = self._sketch(stored, centroids)
                self._sketches.write(size, sp)
                self._centroid_proj[size:need] = cp
            for offset, info in enumerate(infos):
                self._slot_of[info.key] = size + offset
            self._infos.extend(infos)
            if self.directions is None:
                self._fit_directions()

    def remove(self, keys: Sequence[int]) -> int:
        """Remove clips by key (unknown keys are ignored); returns how many were removed."""
        with self.lock.write():
            return self.remove_locked(keys)

    def remove_locked(self, keys: Sequence[int]) -> int:
        """``remove`` for a caller that already holds ``lock.write()``."""
        removed = 0
        for key in keys:
            slot = self._slot_of.pop(int(key), None)
            if slot is None:
                continue
            last = len(self._infos) - 1
            self._faiss.remove_ids(np.array([slot, last] if slot != last else [slot], dtype=np.int64))
            if slot != last:
                moved = self._infos[last]
                self._clips.copy_row(last, slot)
                self._centroids[slot] = self._centroids[last]
                self._centroid_sq[slot] = self._centroid_sq[last]
                self._norm_excess[slot] = self._norm_excess[last]
                if self._sketches is not None:
                    self._sketches.copy_row(last, slot)
                    self._centroid_proj[slot] = self._centroid_proj[last]
                self._infos[slot] = moved
                self._slot_of[moved.key] = slot
                self._faiss.add_with_ids(self._centroids[slot : slot + 1], np.array([slot], dtype=np.int64))
            self._infos.pop()
            removed += 1
        return removed

    # -- reading (hold lock.read()) ---------------------------------------------------------

    def __len__(self) -> int:
        return len(self._infos)

    def __contains__(self, key: int) -> bool:
        return int(key) in self._slot_of

    @property
    def embeddings(self) -> np.ndarray:
        """Dense view ``[N, F, D]`` of every clip's resampled copy, slot order (a read-only map of the
        file for an on-disk index: fine for a look, but searches read with ``clip_rows``)."""
        return self._clips.data[: len(self._infos)]

    @property
    def centroids(self) -> np.ndarray:
        return self._centroids[: len(self._infos)]

    def info(self, slot: int) -> ClipInfo:
        return self._infos[slot]

    def clip_rows(self, slots: np.ndarray) -> np.ndarray:
        """A float32 copy of the stored clips at ``slots`` ``[B, F, D]`` (read from the file for an on-disk index)."""
        return self._clips.take(slots, np.float32)

    def clip_block(self, start: int, stop: int) -> np.ndarray:
        """A float32 copy of the stored clips in slots ``start:stop`` (one read for an on-disk index)."""
        return self._clips.block(start, stop, np.float32)

    def norm_excess_of(self, slots: np.ndarray) -> np.ndarray:
        """Each stored clip's ``mean |x_i|^2 - 1`` (``distances.bounds``), float64."""
        return self._norm_excess[: len(self._infos)][slots].astype(np.float64)

    def slot_of(self, key: int) -> int:
        """The dense slot of the clip with stable ``key`` (KeyError if absent)."""
        return self._slot_of[int(key)]

    def slot_keys(self, slots: np.ndarray) -> np.ndarray:
        return np.fromiter((self._infos[s].key for s in slots), dtype=np.int64, count=len(slots))

    def nearest_centroids(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact k-NN over centroids: squared L2 distances and slots, ``[Q, k]`` each, ascending."""
        k = min(int(k), len(self._infos))
        d2, slots = self._faiss.search(np.ascontiguousarray(queries, dtype=np.float32), k)
        return d2, slots

    def centroid_sq_distances(self, queries: np.ndarray) -> np.ndarray:
        """Squared L2 from each query ``[Q, D]`` to every centroid, ``[Q, N]`` in slot order.

        One pass over the centroids for all queries (``retrieval.knn``), the certified
        search's candidate list; FAISS (``nearest_centroids``) reads them once per query.
        """
        size = len(self._infos)
        return sq_l2_matrix(queries, self._centroids[:size], self._centroid_sq[:size])

    def sliced_bounds(
        self, query: np.ndarray, centroid_d2: np.ndarray, slots: np.ndarray
    ) -> np.ndarray | None:
        """The sliced lower bound (``distances.bounds``) for one query segment and clips at ``slots``.

        ``centroid_d2`` are the squared centroid distances of those slots.
        None until the directions are fitted.
        """
        if self._sketches is None or self.directions is None:
            return None
        u = self.directions.astype(np.float64)
        q_centroid = query.mean(axis=0, dtype=np.float64) @ u
        q_quant = query_quantiles(query, u, self.frames_per_clip)
        out = np.empty(len(slots))
        _kernels.sliced_bound_kernel(
            np.asarray(self._sketches.data),
            self._centroid_proj,
            np.ascontiguousarray(slots, dtype=np.int64),
            np.ascontiguousarray(q_quant),
            np.ascontiguousarray(q_centroid),
            np.ascontiguousarray(centroid_d2, dtype=np.float64),
            out,
        )
        # The sketches are float32 (projections rounded at ~1e-7 relative): the 1e-4 shrink covers that.
        return out * (1.0 - 1e-4)

    def nbytes(self) -> int:
        """Bytes held in RAM: arrays, the FAISS copy of the centroids (not the rows of an on-disk index's file)."""
        small = self._centroids.nbytes + self._centroid_sq.nbytes + self._norm_excess.nbytes
        sketches = 0
        if self._sketches is not None:
            sketches = self._sketches.nbytes_resident(self.capacity) + self._centroid_proj.nbytes
        return int(
            self._clips.nbytes_resident(self.capacity) + small + sketches + self._faiss.ntotal * self.dim * 4
        )

    def file_bytes(self) -> int:
        """Bytes of the on-disk index's file (0 when the index lives in RAM)."""
        files = [self._clips] + ([self._sketches] if self._sketches is not None else [])
        return int(sum(f.capacity * f.row_bytes for f in files if f.in_file))

    def close(self) -> None:
        """Close the on-disk index's file (the index is unusable afterwards)."""
        self._clips.close()
        if self._sketches is not None:
            self._sketches.close()


def _grown(array: np.ndarray, capacity: int, keep: int) -> np.ndarray:
    out = np.empty((capacity, *array.shape[1:]), dtype=array.dtype)
    out[:keep] = array[:keep]
    return out
