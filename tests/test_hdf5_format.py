"""Datasets through HDF5 (robomimic's layout): ours -> HDF5 -> ours is exact, the file reads
with h5py alone, a robomimic file from elsewhere imports with a labels file, bad input is
a clear error."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from rhyme_cli import app
from rhyme_data.dataset import FormatError, KitchenDataset, all_episodes
from rhyme_data.hdf5_format import import_hdf5


def _snapshot(path: Path) -> dict:
    ds = KitchenDataset(path)
    return {
        ep.path: ({k: ep[k] for k in ep.group.array_keys()}, dict(ep.group.attrs))
        for _, _, ep in all_episodes(ds)
    }


def test_ours_to_hdf5_and_back_keeps_every_array_exactly(tiny_dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    file = tmp_path / "tiny.hdf5"
    result = runner.invoke(app, ["data", "export", str(tiny_dataset), "--format", "hdf5", "--out", str(file)])
    assert result.exit_code == 0, result.output
    with h5py.File(file, "r") as f:  # robomimic's layout, with h5py alone
        demos = [n.decode() for n in f["mask/train"][()]]
        demo = f["data"][demos[0]]
        assert demo["obs/agentview_image"].dtype == np.uint8 and demo["actions"].shape[1] == 9
        assert demo.attrs["num_samples"] == len(demo["actions"]) and demo["dones"][-1] == 1
        assert f["data"].attrs["total"] == sum(f["data"][d].attrs["num_samples"] for d in demos)
    back = tmp_path / "back"
    result = runner.invoke(app, ["data", "import-robot", str(file), "--out", str(back)])
    assert result.exit_code == 0, result.output
    before, after = _snapshot(tiny_dataset), _snapshot(back)
    assert set(before) == set(after) and {p.split("/")[0] for p in before} == {
        "robot",
        "play",
        "paired",
        "eval",
    }
    for path, (arrays, attrs) in before.items():
        arrays_back, attrs_back = after[path]
        assert attrs_back == attrs, path
        assert set(arrays_back) == set(arrays), path
        for name, value in arrays.items():
            assert arrays_back[name].dtype == value.dtype and np.array_equal(arrays_back[name], value), (
                path,
                name,
            )
    assert KitchenDataset(back).card == KitchenDataset(tiny_dataset).card


def _foreign(path: Path, lengths: tuple[int, ...] = (12, 9)) -> None:
    """A robomimic file as another lab would write it: low-dim obs, one camera, no labels."""
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        for i, n in enumerate(lengths):
            g = f.create_group(f"data/demo_{i}")
            g["actions"] = rng.standard_normal((n, 9)).astype(np.float32)
            g["obs/qpos"] = rng.standard_normal((n, 30)).astype(np.float32)
            g["obs/agentview_image"] = rng.integers(0, 255, (n, 16, 16, 3), dtype=np.uint8)


def test_a_robomimic_file_from_elsewhere_imports_with_its_labels(tmp_path: Path) -> None:
    _foreign(tmp_path / "lab.hdf5")
    labels = {"demo_0": {"tasks": ["microwave", "kettle"]}, "demo_1": {"tasks": ["light switch"]}}
    (tmp_path / "labels.json").write_text(json.dumps(labels))
    counts = import_hdf5(tmp_path / "lab.hdf5", tmp_path / "ds", tmp_path / "labels.json")
    assert counts["robot"] == 2
    eps = list(KitchenDataset(tmp_path / "ds").episodes("robot"))
    assert eps[0].tasks == ["microwave", "kettle"] and eps[0].segments == [
        ("microwave", 0, 6),
        ("kettle", 6, 12),
    ]
    assert eps[1]["frames"].shape == (9, 16, 16, 3) and eps[1]["states"].shape == (9, 30)
    with h5py.File(tmp_path / "lab.hdf5", "r") as f:
        assert np.array_equal(eps[0]["actions"], f["data/demo_0/actions"][()])


@pytest.mark.parametrize(
    ("make", "labels", "message"),
    [
        (lambda p: p.write_bytes(b"not hdf5 at all"), None, "not a readable HDF5 file"),
        (lambda p: h5py.File(p, "w").close(), None, "no 'data' group"),
        (_foreign, None, "no task labels"),
        (_foreign, {"demo_0": {"tasks": ["dishes"]}}, "unknown tasks"),
    ],
)
def test_bad_input_names_the_file_and_the_problem(tmp_path: Path, make, labels, message) -> None:
    source = tmp_path / "in.hdf5"
    make(source)
    labels_file = None
    if labels is not None:
        labels_file = tmp_path / "labels.json"
        labels_file.write_text(json.dumps(labels))
    with pytest.raises(FormatError, match=message) as info:
        import_hdf5(source, tmp_path / "out", labels_file)
    assert str(source) in str(info.value)


def test_the_cli_refuses_unknown_formats_and_missing_files(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(
        app, ["data", "import-robot", str(tmp_path / "x.hdf5"), "--out", str(tmp_path / "o")]
    )
    assert result.exit_code == 2 and "does not exist" in result.output
    result = runner.invoke(app, ["data", "export", str(tmp_path), "--format", "rlds", "--out", "x"])
    assert result.exit_code == 2 and "unknown format 'rlds'" in result.output
