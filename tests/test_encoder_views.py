"""Views of an encoder run (the same checkpoints, whitened or raw), the modes that need them,
and the manifest that serves each mode with its view."""

from __future__ import annotations

import json

import pytest

from training.encoder.embed import run_whitens
from training.encoder.views import encoder_view, view_path
from training.manifest import Manifest
from training.modes import MODES, base_mode, encoder_whitening, metric_of
from training.policy.prompts import check_embeddings


def _run(tmp_path, whiten: bool):
    run = tmp_path / "encoders" / "sphere-easy"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "step_000010.pt").write_bytes(b"weights")
    (run / "config.json").write_text(
        json.dumps({"whiten": whiten, "align": whiten, "demonstrator": "sphere-easy"})
    )
    return run


def test_modes_say_their_embeddings():
    assert "xskill+whiten" in MODES and base_mode("xskill+whiten") == "xskill"
    assert encoder_whitening("xskill") is False  # the paper's XSkill: raw embeddings
    assert encoder_whitening("xskill+whiten") is True
    assert encoder_whitening("rhyme-ot") is None  # the encoder as trained
    assert metric_of("rhyme-tcc") == "tcc" and metric_of("xskill+whiten") is None


def test_a_view_shares_the_checkpoints_and_switches_whitening(tmp_path):
    base = _run(tmp_path, whiten=True)
    view = encoder_view(base, view_path(base, False), whiten=False)
    assert view.name == "sphere-easy+raw" and (view / "checkpoints").is_symlink()
    assert (view / "checkpoints" / "step_000010.pt").read_bytes() == b"weights"
    config = json.loads((view / "config.json").read_text())
    assert config["whiten"] is False and config["align"] is False and "view_of" not in config
    assert json.loads((view / "run.json").read_text()) == {
        "demonstrator": "sphere-easy",
        "view_of": str(base),
    }
    assert run_whitens(base) and not run_whitens(view)
    assert encoder_view(base, view, whiten=False) == view  # a resumed run keeps it
    with pytest.raises(ValueError, match="whiten=False"):
        encoder_view(base, view, whiten=True)
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(ValueError, match="is not a view"):
        encoder_view(base, other, whiten=False)
    with pytest.raises(FileNotFoundError, match="not a trained encoder run"):
        encoder_view(tmp_path / "missing", tmp_path / "v", whiten=True)


def test_a_policy_is_refused_an_encoder_with_other_embeddings_than_its_mode_is_defined_on(tmp_path):
    whitening, raw = _run(tmp_path / "a", whiten=True), _run(tmp_path / "b", whiten=False)
    check_embeddings("xskill", raw)
    check_embeddings("xskill+whiten", whitening)
    check_embeddings("rhyme-ot", whitening)  # defined on the encoder as trained
    check_embeddings("rhyme-ot", raw)
    with pytest.raises(ValueError, match="rhyme encoder view --encoder .* --no-whiten"):
        check_embeddings("xskill", whitening)
    with pytest.raises(ValueError, match="--whiten --out VIEW"):
        check_embeddings("xskill+whiten", raw)


def test_training_a_view_is_refused(tmp_path):
    from training.encoder.config import preset
    from training.encoder.trainer import train

    base = _run(tmp_path, whiten=False)
    view = encoder_view(base, view_path(base, True), whiten=True)
    (view / "checkpoints").unlink()  # the trainer refuses before it reads any checkpoint
    with pytest.raises(ValueError, match="is a view of the encoder run"):
        train(preset("tiny"), tmp_path / "data", "sphere-easy", view, progress=False)


def test_the_manifest_serves_a_mode_with_its_own_encoder(tmp_path):
    base = _run(tmp_path, whiten=False)
    view = encoder_view(base, view_path(base, True), whiten=True)
    path = tmp_path / "manifest.json"
    Manifest(
        encoders={"sphere-easy": str(base)},
        policies={"sphere-easy": {"xskill": str(base), "xskill+whiten": str(base)}},
        policy_encoders={"sphere-easy": {"xskill+whiten": str(view)}},
    ).save(path)
    manifest = Manifest.load(path)
    assert manifest.encoder("sphere-easy") == base
    assert manifest.encoder("sphere-easy", "xskill") == base
    assert manifest.encoder("sphere-easy", "xskill+whiten") == view
    old = json.loads(path.read_text())
    del old["policy_encoders"]  # a manifest written before views
    path.write_text(json.dumps(old))
    assert Manifest.load(path).encoder("sphere-easy", "xskill+whiten") == base
