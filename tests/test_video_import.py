"""A folder of demonstrator videos with a labels file -> a dataset's play/eval splits:
one command, progress, reruns import nothing twice, every refusal named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rhyme_cli import app
from rhyme_data.dataset import KitchenDataset
from rhyme_data.labels import LabelsError, read_labels
from rhyme_data.video import write_video
from rhyme_data.video_decode import decode_video
from sim.tasks import TASK_NAMES


def _videos(folder: Path, n: int) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    names = []
    for i in range(n):
        frames = np.zeros((10, 32, 32, 3), np.uint8)
        frames[..., 0] = (5 * i) % 256  # every video different
        frames[..., 2] = i // 50 * 100
        frames[:, :, :, 1] = np.arange(10)[:, None, None] * 20
        names.append(write_video(folder / f"v{i:03d}.mp4", frames).name)
    return names


def test_a_folder_of_100_videos_imports_in_one_command_and_only_once(tmp_path: Path) -> None:
    folder, out = tmp_path / "videos", tmp_path / "ds"
    names = _videos(folder, 100)
    rows = ["file,tasks,split"] + [
        f"{n},{TASK_NAMES[i % 7]};{TASK_NAMES[(i + 1) % 7]},{'eval' if i < 5 else 'play'}"
        for i, n in enumerate(names)
    ]
    (tmp_path / "labels.csv").write_text("\n".join(rows) + "\n")
    args = ["data", "import-videos", str(folder), "--labels", str(tmp_path / "labels.csv")]
    args += ["--demonstrator", "human", "--out", str(out), "--image-size", "32"]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    assert '"imported": 100' in first.output
    ds = KitchenDataset(out)
    play, prompts = list(ds.episodes("play", "human")), list(ds.episodes("eval", "human"))
    assert (len(play), len(prompts)) == (95, 5) and "human" in ds.demonstrators
    clip = play[0]
    assert clip.group.attrs["source"] == "v005.mp4" and clip.tasks == [TASK_NAMES[5], TASK_NAMES[6]]
    assert clip.segments == [(TASK_NAMES[5], 0, len(clip)), (TASK_NAMES[6], 0, len(clip))]
    assert prompts[0].segments[0][2] == prompts[0].segments[1][1]  # a prompt's tasks follow each other
    # The frames are what the service's decoder makes of the same file.
    assert np.array_equal(clip["frames"], decode_video((folder / "v005.mp4").read_bytes(), 32))
    second = CliRunner().invoke(app, args)
    assert (
        second.exit_code == 0
        and '"imported": 0' in second.output
        and '"already_imported": 100' in second.output
    )
    assert len(list(KitchenDataset(out).episodes("play", "human"))) == 95


def test_every_video_or_row_that_is_not_imported_is_named_with_the_reason(tmp_path: Path) -> None:
    folder, out = tmp_path / "videos", tmp_path / "ds"
    a, b, c, d = _videos(folder, 4)
    (folder / "copy.mp4").write_bytes((folder / a).read_bytes())  # the same video twice
    (folder / "broken.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"\x00" * 64)
    labels = [
        {"file": a, "tasks": "kettle"},
        {"file": b, "tasks": ["washing up"]},
        {"file": "copy.mp4", "tasks": "kettle"},
        {"file": "broken.mp4", "tasks": "microwave"},
        {"file": "gone.mp4", "tasks": "microwave"},
        {"file": d, "tasks": "kettle", "split": "test"},
    ]  # and no row for c
    (tmp_path / "labels.json").write_text(json.dumps(labels))
    args = ["data", "import-videos", str(folder), "--labels", str(tmp_path / "labels.json")]
    result = CliRunner().invoke(app, [*args, "--demonstrator", "human", "--out", str(out)])
    assert result.exit_code == 1 and "6 file(s) not imported" in result.output
    refused = {
        r["file"]: r["why"]
        for r in json.loads(
            result.output[result.output.index('{\n  "imported"') : result.output.rindex("}") + 1]
        )["refused"]
    }
    assert "unknown tasks ['washing up']" in refused[b]
    assert refused[c] == "no labels row for it"
    assert refused.get(a) == "the same video as copy.mp4"  # files are taken in name order
    assert refused["broken.mp4"].startswith("does not decode")
    assert "not in" in refused["gone.mp4"] and "unknown split 'test'" in refused[d]
    assert len(list(KitchenDataset(out).episodes("play", "human"))) == 1


def test_labels_files_in_both_forms(tmp_path: Path) -> None:
    (tmp_path / "l.json").write_text(json.dumps({"a.mp4": "kettle", "b.mp4": ["microwave", "kettle"]}))
    rows = read_labels(tmp_path / "l.json")
    assert [(r.file, r.tasks, r.split) for r in rows] == [
        ("a.mp4", ["kettle"], "play"),
        ("b.mp4", ["microwave", "kettle"], "play"),
    ]
    (tmp_path / "l.csv").write_text("name,what\nx,y\n")
    result = CliRunner().invoke(
        app,
        [
            "data",
            "import-videos",
            str(tmp_path),
            "--labels",
            str(tmp_path / "l.csv"),
            "--demonstrator",
            "h",
            "--out",
            str(tmp_path / "o"),
        ],
    )
    assert result.exit_code == 2 and "needs a header with 'file' and 'tasks'" in result.output
    assert "its header has ['name', 'what']" in result.output


def test_import_videos_takes_a_file_task_header_and_json_task_rows(tmp_path: Path) -> None:
    """``rhyme data import-videos`` with one task per video, as a ``file,task`` CSV and as JSON
    rows with ``"task"``."""
    folder = tmp_path / "videos"
    names = _videos(folder, 4)
    (tmp_path / "labels.csv").write_text(
        "file,task\n" + "".join(f"{n},{TASK_NAMES[i]}\n" for i, n in enumerate(names))
    )
    rows = [{"file": n, "task": TASK_NAMES[i]} for i, n in enumerate(names)]
    (tmp_path / "labels.json").write_text(json.dumps(rows))
    for labels in ("labels.csv", "labels.json"):
        out = tmp_path / f"ds-{labels}"
        args = ["data", "import-videos", str(folder), "--labels", str(tmp_path / labels)]
        result = CliRunner().invoke(
            app, [*args, "--demonstrator", "human", "--out", str(out), "--image-size", "32"]
        )
        assert result.exit_code == 0 and '"imported": 4' in result.output, result.output
        clips = list(KitchenDataset(out).episodes("play", "human"))
        assert [c.tasks for c in clips] == [[t] for t in TASK_NAMES[:4]]


def test_labels_take_one_task_per_video_under_task_or_tasks(tmp_path):
    """The common case, one task per video: a ``file,task`` CSV header and JSON rows with
    ``"task"`` read like their ``tasks`` forms; a JSON row with neither names its keys."""
    (tmp_path / "one.csv").write_text("file, task\na.mp4,kettle\nb.mp4,microwave;kettle\n")
    assert [(r.file, r.tasks) for r in read_labels(tmp_path / "one.csv")] == [
        ("a.mp4", ["kettle"]),
        ("b.mp4", ["microwave", "kettle"]),
    ]
    rows = [{"file": "a.mp4", "task": "kettle"}, {"file": "b.mp4", "task": ["light switch"], "split": "eval"}]
    (tmp_path / "one.json").write_text(json.dumps(rows))
    assert [(r.file, r.tasks, r.split) for r in read_labels(tmp_path / "one.json")] == [
        ("a.mp4", ["kettle"], "play"),
        ("b.mp4", ["light switch"], "eval"),
    ]
    (tmp_path / "bad.json").write_text(json.dumps([{"file": "a.mp4", "label": "kettle"}]))
    with pytest.raises(
        LabelsError, match=r"row 0 needs 'file' and 'tasks' \(or 'task'\); it has \['file', 'label'\]"
    ):
        read_labels(tmp_path / "bad.json")
