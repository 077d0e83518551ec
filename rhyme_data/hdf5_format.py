"""Our datasets in and out of HDF5, in robomimic's layout (readable with h5py alone).

Export writes one file::

    FILE.hdf5                                attrs: rhyme_card (card.json, as JSON)
        data/                                robomimic: attrs total (frames), env_args (JSON)
            demo_0/                          one robot episode; attrs num_samples, rhyme_path,
                actions        float32 [T, A]          rhyme_attrs (tasks, segments, seed... as JSON)
                states         float32 [T, S]
                rewards, dones float32 / uint8 [T]     zeros; dones[-1] = 1
                obs/agentview_image uint8 [T, H, W, 3]
                obs/qpos       float32 [T, S]          the observation (our ``states``)
                obs/ee_pos     float32 [T, 3]
                action_noise   float32 [T, A]          DART noise added before execution
        mask/train                           the demo names (robomimic's filter keys)
        rhyme/<split>/<demonstrator>/<name>/ demonstrator clips, paired episodes and eval prompts,
                                             arrays as in data.zarr; attrs rhyme_attrs

Every array is stored losslessly (gzip), so ours -> HDF5 -> ours is exact; each group's
``rhyme_arrays`` attribute maps our array names to its datasets.

Import reads such a file back, or a robomimic file from elsewhere: each ``data/demo_*``
becomes a robot episode (``actions``; ``states`` or else ``obs/qpos``; the first
``uint8 [T, H, W, 3]`` observation as ``frames``), with its task labels from the file's
``rhyme_attrs`` or a labels file: JSON ``{demo: {"tasks": [...], "segments": [[task, start,
end], ...]}}`` (``segments`` optional: the tasks then split the episode evenly).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from rhyme_data.dataset import (
    CARD,
    STORE,
    FormatError,
    KitchenDataset,
    all_episodes,
    import_card,
    labelled_attrs,
    write_episode,
)

ROBOT_ARRAYS = {  # our name -> the dataset inside a robomimic demo group
    "frames": "obs/agentview_image",
    "states": "states",
    "actions": "actions",
    "action_noise": "action_noise",
    "ee": "obs/ee_pos",
}


def _write(group: Any, name: str, value: np.ndarray) -> None:
    chunks = (min(32, max(1, value.shape[0])),) + value.shape[1:] if value.ndim else None
    group.create_dataset(name, data=value, compression="gzip", compression_opts=4, chunks=chunks)


def export_hdf5(dataset: str | Path, out: str | Path, progress: Callable[[int], None] | None = None) -> dict:
    """Write ``dataset`` to the HDF5 file ``out``; returns the counts written."""
    import h5py

    ds = KitchenDataset(dataset)
    counts = {"robot": 0, "play": 0, "paired": 0, "eval": 0}
    demo_names: list[str] = []
    total = 0
    with h5py.File(out, "w") as f:
        f.attrs["rhyme_card"] = json.dumps(ds.card)
        data = f.create_group("data")
        for split, _demo, ep in all_episodes(ds):
            attrs = json.dumps(dict(ep.group.attrs))
            arrays = {name: ep[name] for name in ep.group.array_keys()}
            if split == "robot":
                name = f"demo_{counts['robot']}"
                g = data.create_group(name)
                mapping = {k: ROBOT_ARRAYS.get(k, k) for k in arrays}
                for ours, theirs in mapping.items():
                    _write(g, theirs, arrays[ours])
                _write(g, "obs/qpos", arrays["states"])
                n = len(arrays["actions"])
                _write(g, "rewards", np.zeros(n, np.float32))
                _write(g, "dones", (np.arange(n) == n - 1).astype(np.uint8))
                g.attrs["num_samples"] = n
                demo_names.append(name)
                total += n
            else:
                g = f.require_group(f"rhyme/{ep.path}")
                mapping = {k: k for k in arrays}
                for ours in arrays:
                    _write(g, ours, arrays[ours])
            g.attrs["rhyme_path"] = ep.path
            g.attrs["rhyme_attrs"] = attrs
            g.attrs["rhyme_arrays"] = json.dumps(mapping)
            counts[split] += 1
            if progress is not None:
                progress(1)
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(
            {"env_name": "rhyme/FrankaKitchen-v0", "type": "rhyme", "env_kwargs": {}}
        )
        f.create_dataset("mask/train", data=np.array(demo_names, dtype="S"))
    return counts


def _image_key(obs: Any) -> str | None:
    for key in sorted(obs):
        item = obs[key]
        if getattr(item, "dtype", None) == np.uint8 and len(item.shape) == 4 and item.shape[-1] == 3:
            return key
    return None


def _robot_arrays(demo: Any, where: str) -> dict[str, np.ndarray]:
    if "rhyme_arrays" in demo.attrs:
        mapping = json.loads(demo.attrs["rhyme_arrays"])
        return {ours: demo[theirs][()] for ours, theirs in mapping.items()}
    if "actions" not in demo:
        raise FormatError(f"{where}: no 'actions' dataset")
    if "states" in demo:
        states = demo["states"][()]
    elif "obs" in demo and "qpos" in demo["obs"]:
        states = demo["obs/qpos"][()]
    else:
        raise FormatError(f"{where}: no 'states' or 'obs/qpos' dataset for the observation")
    image = _image_key(demo["obs"]) if "obs" in demo else None
    if image is None:
        raise FormatError(f"{where}: no camera images (a uint8 [T, H, W, 3] dataset under obs/)")
    arrays = {"frames": demo[f"obs/{image}"][()], "states": states, "actions": demo["actions"][()]}
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) != 1:
        raise FormatError(f"{where}: arrays of different lengths {lengths}")
    return arrays


def _labels_of(name: str, demo: Any, labels: dict | None, length: int, where: str) -> dict:
    if "rhyme_attrs" in demo.attrs:
        return json.loads(demo.attrs["rhyme_attrs"])
    if labels is None or name not in labels:
        raise FormatError(f"{where}: no task labels (give a labels file with an entry for {name!r})")
    entry = labels[name]
    return labelled_attrs(entry.get("tasks", []), length, where, entry.get("segments"))


def import_hdf5(
    source: str | Path,
    out: str | Path,
    labels_file: str | Path | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """A dataset directory ``out`` from the HDF5 file ``source``; returns the counts imported."""
    import h5py

    source, out = Path(source), Path(out)
    labels = json.loads(Path(labels_file).read_text()) if labels_file else None
    try:
        f = h5py.File(source, "r")
    except OSError as exc:
        raise FormatError(f"{source}: not a readable HDF5 file ({exc})") from None
    with f:
        if "data" not in f:
            raise FormatError(f"{source}: no 'data' group (robomimic layout: data/demo_*)")
        card = json.loads(f.attrs["rhyme_card"]) if "rhyme_card" in f.attrs else None
        out.mkdir(parents=True, exist_ok=True)
        root = zarr.open_group(str(out / STORE), mode="a")
        counts = {"robot": 0, "play": 0, "paired": 0, "eval": 0}
        demos = sorted(f["data"], key=lambda k: (len(k), k))  # demo_2 before demo_10
        image_size = None
        for i, name in enumerate(demos):
            demo, where = f["data"][name], f"{source}:data/{name}"
            arrays = _robot_arrays(demo, where)
            attrs = _labels_of(name, demo, labels, len(arrays["actions"]), where)
            attrs.pop("complete", None)
            path = str(demo.attrs.get("rhyme_path", f"robot/ep_{i:06d}"))
            write_episode(root, path, arrays, attrs)
            image_size = image_size or int(arrays["frames"].shape[1])
            counts["robot"] += 1
            if progress is not None:
                progress(1)
        if "rhyme" in f:

            def visit(name: str, item: Any) -> None:
                if isinstance(item, h5py.Group) and "rhyme_arrays" in item.attrs:
                    mapping = json.loads(item.attrs["rhyme_arrays"])
                    attrs = json.loads(item.attrs["rhyme_attrs"])
                    attrs.pop("complete", None)
                    write_episode(root, name, {k: item[v][()] for k, v in mapping.items()}, attrs)
                    counts[name.split("/")[0]] += 1
                    if progress is not None:
                        progress(1)

            f["rhyme"].visititems(visit)
    if card is None:  # a robomimic file from elsewhere: the card already there, or what we know
        card = import_card(out, source, image_size)
    (out / CARD).write_text(json.dumps(card, indent=2))
    return counts
