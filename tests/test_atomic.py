"""rhyme_common.atomic: the write that every cache and checkpoint goes through."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from rhyme_common.atomic import atomic_path, write_text_atomic


def test_concurrent_writers_of_one_cache_each_get_their_own_temporary_file(tmp_path: Path) -> None:
    # Two trainings embedding the same dataset once renamed each other's fixed ".x.tmp" away
    # (FileNotFoundError in the slower one). Now every writer succeeds and one whole file wins.
    target = tmp_path / "robot.npz"
    started: list[Path] = []

    def write(value: int) -> None:
        with atomic_path(target) as tmp, tmp.open("wb") as fh:
            started.append(tmp)
            np.savez(fh, z=np.full(1000, value))

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(write, range(8)))
    assert len(set(started)) == 8
    z = np.load(target)["z"]
    assert len(set(z.tolist())) == 1 and int(z[0]) in range(8)
    assert [p.name for p in tmp_path.iterdir()] == ["robot.npz"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "card.json"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["card.json"]


def test_the_written_file_has_the_usual_permissions(tmp_path: Path) -> None:
    # A service that runs as another user must be able to read the checkpoints a job wrote.
    plain, atomic = tmp_path / "plain", tmp_path / "atomic"
    plain.write_text("x")
    write_text_atomic(atomic, "x")
    assert atomic.stat().st_mode == plain.stat().st_mode


def test_suffix_is_kept_for_writers_that_append_their_own(tmp_path: Path) -> None:
    target = tmp_path / "imagined.npz"
    with atomic_path(target, suffix=".npz") as tmp:
        assert tmp.name.endswith(".npz")
        np.savez(tmp, a=np.arange(3))  # np.savez would append ".npz" to a name without it
    assert np.load(target)["a"].tolist() == [0, 1, 2]
