"""`rhyme sim` / `rhyme data` commands: results as JSON, bad arguments refused clearly."""

import json

import pytest
from typer.testing import CliRunner

from rhyme_cli import app

runner = CliRunner()


def test_expert_json():
    result = runner.invoke(
        app,
        [
            "sim",
            "expert",
            "--tasks",
            "slide cabinet,light switch",
            "--seeds",
            "0-1",
            "--workers",
            "1",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["episodes"] == 2 and set(out["per_task"]) == {"slide cabinet", "light switch"}
    assert 0.0 <= out["sequence_success"] <= 1.0


@pytest.mark.parametrize(
    "args, message",
    [
        (["sim", "expert", "--tasks", "kettle,toaster"], "unknown task"),
        (["sim", "expert", "--tasks", "kettle", "--seeds", "9-3"], "bad --seeds"),
        (["sim", "expert", "--tasks", "hinge cabinet,kettle,slide cabinet"], "put the slide cabinet first"),
        (["data", "generate", "--preset", "huge", "--out", "x"], "unknown preset"),
        (["data", "generate", "--out", "x", "--workers", "0"], "--workers"),
        (["data", "generate", "--out", "x", "--holdout", "kettle,kettle"], "distinct"),
        (["data", "show", "/nonexistent/dir"], "not a dataset"),
        (["data", "generate", "--out", "x", "--noisy-share", "2"], "noisy share must be within [0, 1]"),
        (["data", "generate", "--out", "x", "--noise-sigma", "0.3"], "noise sigma must be within"),
    ],
)
def test_bad_arguments(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.output


def test_show_gallery_and_video(tiny_dataset, tmp_path):
    result = runner.invoke(app, ["data", "show", str(tiny_dataset), "--json"])
    assert result.exit_code == 0
    summary = json.loads(result.stdout)
    assert summary["robot"]["episodes"] == 3 and summary["image_size"] == 64
    assert set(summary["eval"]) == {"robot", "sphere-easy", "sphere-medium", "sphere-hard"}
    png = tmp_path / "g.png"
    assert runner.invoke(app, ["data", "gallery", str(tiny_dataset), "--out", str(png)]).exit_code == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    mp4 = tmp_path / "v.mp4"
    result = runner.invoke(
        app,
        [
            "data",
            "export-video",
            str(tiny_dataset),
            "--split",
            "play",
            "--demonstrator",
            "sphere-hard",
            "--index",
            "1",
            "--out",
            str(mp4),
        ],
    )
    assert result.exit_code == 0, result.output
    import av

    with av.open(str(mp4)) as f:
        assert sum(1 for _ in f.decode(video=0)) > 10
    bad = runner.invoke(
        app,
        [
            "data",
            "export-video",
            str(tiny_dataset),
            "--split",
            "play",
            "--demonstrator",
            "sphere-hard",
            "--index",
            "999",
            "--out",
            str(mp4),
        ],
    )
    assert bad.exit_code == 2 and "no complete episode" in bad.output
