"""Reading robot embedding sequences for offline Imagine-Demo.

Accepted containers, one array ``[T, D]`` per episode, keyed by episode id:

* ``.npz`` (numpy): one entry per episode;
* ``.h5`` / ``.hdf5`` (HDF5): datasets in the root group, or in a group named after a
  colon (``file.h5:embeddings``);
* a zarr group directory (``.zarr``), arrays at its top level (or ``dir.zarr:group``).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np


class EpisodeArrays(Mapping[str, np.ndarray]):
    """Lazy read-only mapping from episode id to its float32 embeddings."""

    def __init__(self, source: Any, keys: list[str], closer: Any = None) -> None:
        self._source = source
        self._keys = keys
        self._closer = closer

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._keys:
            raise KeyError(key)
        return np.asarray(self._source[key][...], dtype=np.float32)

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)

    def close(self) -> None:
        if self._closer is not None:
            self._closer()


def open_episodes(spec: str | Path) -> EpisodeArrays:
    text = str(spec)
    path_text, _, group = text.partition(":") if not Path(text).exists() else (text, "", "")
    path = Path(path_text)
    if not path.exists():
        raise FileNotFoundError(f"no such file or directory: {path}")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        data = np.load(path, allow_pickle=False)
        return EpisodeArrays(data, sorted(data.files), data.close)
    if suffix in (".h5", ".hdf5"):
        import h5py

        handle = h5py.File(path, "r")
        node = handle[group] if group else handle
        keys = sorted(k for k, v in node.items() if isinstance(v, h5py.Dataset))
        return EpisodeArrays(node, keys, handle.close)
    if path.is_dir():
        import zarr

        node = zarr.open_group(str(path), mode="r")
        if group:
            node = node[group]
        keys = sorted(name for name, _ in node.arrays())
        return EpisodeArrays(node, keys)
    raise ValueError(f"{path}: expected an .npz, .h5/.hdf5 file or a zarr directory")
