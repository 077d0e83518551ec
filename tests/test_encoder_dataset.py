"""Encoder on the generated tiny dataset: train -> embed (cached npz) -> eval, through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rhyme_cli import app
from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import cache_dir, load_embeddings

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("encoder") / "run"
    args = ["encoder", "train", "--data", str(tiny_dataset), "--demonstrator", "sphere-easy"]
    result = runner.invoke(app, [*args, "--preset", "tiny", "--out", str(out), "--steps", "3", "--quiet"])
    assert result.exit_code == 0, result.output
    return out


def test_train_writes_run(run):
    assert (run / "checkpoints" / "step_000003.pt").is_file()
    assert (run / "losses.png").is_file()
    assert json.loads((run / "config.json").read_text())["preset"] == "tiny"
    # The alignment probe ran at the end of training (probe_every is past 3 steps).
    rows = [json.loads(line) for line in (run / "alignment.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [3]
    for key in ("knn_purity", "paired_match", "prototype_overlap", "prototype_span"):
        assert 0.0 <= rows[0][key] <= 1.0, key
    assert -1.0 <= rows[0]["centroid_cosine"] <= 1.0
    assert (run / "alignment.png").read_bytes()[:4] == b"\x89PNG"


def test_embed_every_video(run, tiny_dataset):
    result = runner.invoke(
        app, ["encoder", "embed", "--encoder", str(run), "--data", str(tiny_dataset), "--quiet"]
    )
    assert result.exit_code == 0, result.output
    folder = cache_dir(run, tiny_dataset)
    ds = KitchenDataset(tiny_dataset)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["dim"] == 256 and manifest["step"] == 3
    expected = [("robot", None)] + [(s, d) for s in ("play", "paired") for d in ds.demonstrators]
    expected += [("eval", d) for d in ds.card["eval_demonstrators"]]
    for split, demo in expected:
        name = "robot.npz" if split == "robot" else f"{split}-{demo}.npz"
        episodes = list(ds.episodes(split, demo))
        with np.load(folder / name) as data:
            assert sorted(data.files) == sorted(ep.path for ep in episodes)
            for ep in episodes:
                z = data[ep.path]
                assert z.shape == (len(ep), 256) and z.dtype == np.float32
                np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-5)
    # Cached: a second call reuses the files.
    stamp = (folder / "robot.npz").stat().st_mtime_ns
    robot = load_embeddings(run, tiny_dataset, "robot")
    assert (folder / "robot.npz").stat().st_mtime_ns == stamp
    assert set(robot) == {ep.path for ep in ds.episodes("robot")}


def test_eval_json(run, tiny_dataset, tmp_path):
    args = ["encoder", "eval", "--encoder", str(run), "--data", str(tiny_dataset), "--json"]
    result = runner.invoke(app, [*args, "--demonstrator", "sphere-easy", "--demonstrator", "sphere-hard"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    ds = KitchenDataset(tiny_dataset)
    segments = sum(len(ep.segments) for ep in ds.episodes("robot"))
    assert report["sphere-easy"]["queries"] == segments
    # sphere-hard queries are windows of two consecutive tasks.
    assert report["sphere-hard"]["queries"] == segments - ds.count("robot")[0]
    assert report["sphere-hard"]["tasks_per_query"] == 2
    for demo in ("sphere-easy", "sphere-hard"):
        for method in ("ot", "tcc", "frame_centroid", "frame_best"):
            assert 0.0 <= report[demo][method] <= 1.0
        confusion = report[demo]["ot_confusion"]  # every query counted once, hits on the diagonal
        assert sum(sum(row.values()) for row in confusion.values()) == report[demo]["queries"]
        hits = sum(row.get(q, 0) for q, row in confusion.items())
        assert hits == round(report[demo]["ot"] * report[demo]["queries"])
        assert (run / f"eval-tsne-{demo}.png").is_file() and (run / f"eval-ot-{demo}.png").is_file()
        for key in ("knn_purity", "paired_match", "prototype_overlap", "prototype_span"):
            assert 0.0 <= report[demo][key] <= 1.0, key
        assert -1.0 <= report[demo]["centroid_cosine"] <= 1.0
        assert report[demo]["ln_k"] == pytest.approx(np.log(32), abs=1e-3)  # the tiny preset's 32 prototypes
        assert report[demo]["swav_loss_final"] > 0


def test_unknown_demonstrator_is_a_clean_error(tiny_dataset, tmp_path):
    args = ["encoder", "train", "--data", str(tiny_dataset), "--demonstrator", "nobody", "--preset", "tiny"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "r"), "--quiet"])
    assert result.exit_code == 2
    assert "unknown demonstrator" in result.output


def test_paired_shares_are_nested_subsets():
    from training.encoder.data import paired_subset

    keys = [f"ep_{i:06d}" for i in range(40)]
    subsets = [paired_subset(keys, s) for s in (0.0, 0.1, 0.25, 0.5, 1.0)]
    assert [len(s) for s in subsets] == [0, 4, 10, 20, 40]
    assert all(a <= b for a, b in zip(subsets, subsets[1:], strict=False))
    assert paired_subset(list(reversed(keys)), 0.25) == subsets[2]  # order of the input is irrelevant
    assert len(paired_subset(keys[:3], 0.01)) == 1  # a share > 0 keeps at least one episode
    with pytest.raises(ValueError, match="paired share"):
        paired_subset(keys, 1.5)


def test_q5_fine_tunes_one_run_per_share_from_the_same_weights(run, tiny_dataset, tmp_path):
    import torch

    out, curve_json, png = tmp_path / "q5", tmp_path / "q5.json", tmp_path / "q5.png"
    args = [
        "encoder",
        "q5",
        "--encoder",
        str(run),
        "--data",
        str(tiny_dataset),
        "--demonstrator",
        "sphere-easy",
    ]
    args += ["--out", str(out), "--shares", "0,0.5,1", "--steps", "2", "--json", str(curve_json)]
    result = runner.invoke(app, [*args, "--figure", str(png), "--quiet"])
    assert result.exit_code == 0, result.output
    curve = json.loads(curve_json.read_text())
    assert curve["shares"] == [0.0, 0.5, 1.0] and curve["steps"] == 2
    assert len(curve["ot"]) == 3 and all(0.0 <= v <= 1.0 for v in curve["ot"])
    assert curve["command"].startswith("rhyme encoder q5 ")
    assert png.read_bytes()[:4] == b"\x89PNG"
    base = torch.load(run / "checkpoints" / "step_000003.pt", weights_only=False)
    for name, weight, paired in (("share-000", 0.0, 0), ("share-050", 1.0, 0.5), ("share-100", 1.0, 1.0)):
        cfg = json.loads((out / name / "config.json").read_text())
        assert (cfg["task_weight"], cfg["paired_share"]) == (weight, paired)
        assert json.loads((out / name / "run.json").read_text())["init"].endswith("step_000003.pt")
        tuned = torch.load(out / name / "checkpoints" / "step_000002.pt", weights_only=False)
        assert tuned["step"] == 2
        rows = [json.loads(line) for line in (out / name / "metrics.jsonl").read_text().splitlines()]
        assert (rows[-1]["task"] > 0) == (weight > 0)
        # Started from the base weights: close to them after 2 steps, not a fresh initialisation.
        drift = max((tuned["model"][k] - v).abs().max().item() for k, v in base["model"].items())
        assert drift < 0.1
    # A rerun reads each share's scores from its cache, until the checkpoint changes.
    cache = out / "share-000" / "retrieval.json"
    saved = json.loads(cache.read_text())
    assert saved["key"]["checkpoint"] == "step_000002.pt" and saved["scores"]["ot"] == curve["ot"][0]
    # The data is named by its card hash, as the share's embedding cache is.
    assert (out / "share-000" / "embeddings" / saved["key"]["data"]).is_dir()
    saved["scores"]["ot"] = 0.123
    cache.write_text(json.dumps(saved))
    assert runner.invoke(app, [*args, "--quiet"]).exit_code == 0
    assert json.loads(curve_json.read_text())["ot"][0] == 0.123
    longer = [a if a != "2" else "3" for a in args]  # --steps 3: one more step, a new checkpoint
    assert runner.invoke(app, [*longer, "--quiet"]).exit_code == 0
    assert json.loads(cache.read_text())["key"]["checkpoint"] == "step_000003.pt"
    assert json.loads(curve_json.read_text())["ot"][0] != 0.123
    bad = runner.invoke(app, [*args[:-2], "--shares", "0,2", "--quiet"])
    assert bad.exit_code == 2 and "within [0, 1]" in bad.output
