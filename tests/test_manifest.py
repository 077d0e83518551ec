"""The reproduction manifest: written by `rhyme reproduce`, read by `rhyme serve`."""

from __future__ import annotations

import json

import pytest

from training.manifest import Manifest, ManifestError


def test_a_manifest_round_trips_and_resolves_paths_against_its_folder(tmp_path, monkeypatch) -> None:
    run = tmp_path / "run"
    for sub in ("enc", "store", "pol"):
        (run / sub).mkdir(parents=True)
    written = Manifest(data="data", encoders={"sphere-easy": "enc"}, stores={"sphere-easy": "store"})
    written.policies["sphere-easy"] = {"rhyme-ot": str(run / "pol")}  # absolute paths stay as they are
    written.save(run / "manifest.json")
    assert set(json.loads((run / "manifest.json").read_text())) == {
        "data",
        "encoders",
        "stores",
        "policies",
        "policy_encoders",  # modes served by a view of the encoder (none here)
    }
    monkeypatch.chdir(tmp_path)  # relative entries resolve against the manifest's folder, not the cwd
    read = Manifest.load(run / "manifest.json")
    assert read == written
    assert read.encoder("sphere-easy") == run / "enc" and read.store("sphere-easy") == run / "store"
    assert read.policy("sphere-easy", "rhyme-ot") == run / "pol" and read.store("sphere-hard") is None


@pytest.mark.parametrize(
    ("content", "ask", "message"),
    [
        (None, None, "does not exist"),
        ("{not json", None, "not valid JSON"),
        ('{"encoders": []}', None, "'encoders' is not an object"),
        ('{"encoders": {"sphere-easy": "enc"}}', ("encoder", "sphere-hard"), "no encoder for 'sphere-hard'"),
        (
            '{"encoders": {"sphere-easy": "gone"}}',
            ("encoder", "sphere-easy"),
            "the encoder 'gone' does not exist",
        ),
        (
            '{"policies": {"sphere-easy": {}}}',
            ("policy", "sphere-easy", "oracle"),
            "no sphere-easy policy for 'oracle'",
        ),
    ],
)
def test_a_bad_manifest_says_what_is_wrong(tmp_path, content, ask, message) -> None:
    path = tmp_path / "manifest.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ManifestError, match=message):
        manifest = Manifest.load(path)
        getattr(manifest, ask[0])(*ask[1:])
