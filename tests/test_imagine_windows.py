"""``benchmarks/imagine_windows.py``: Imagine-Demo's windows, widened, answered by the encoder and
by the object state."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "imagine_windows.py"
sys.path.insert(0, str(SCRIPT.parent))

from imagine_windows import parse_window, windows  # noqa: E402

from retrieval.resample import segment_bounds  # noqa: E402


def test_unwidened_windows_are_imagine_demos_own_chunks():
    for length in (4, 97, 285):
        assert windows(length, 4, 0.0) == segment_bounds(length, 4)


def test_widened_windows_grow_on_both_sides_and_stay_in_the_episode():
    assert windows(100, 4, 1.0) == [(0, 50), (0, 75), (25, 100), (50, 100)]
    assert windows(100, 2, 0.5) == [(0, 75), (25, 100)]


@pytest.mark.parametrize("text", ["0", "4:-1", "x", "4:y"])
def test_a_bad_scheme_is_refused_with_its_text(text):
    with pytest.raises(ValueError, match=re.escape(repr(text))):
        parse_window(text)


@pytest.mark.slow  # needs the tiny reproduction
def test_each_scheme_is_scored_for_the_encoder_and_the_state_oracle(
    tiny_reproduction, tiny_dataset, tmp_path
):
    demo = sorted(p.name for p in (tiny_reproduction / "encoders").iterdir())[0]
    out = tmp_path / "windows.json"
    args = ["--run", str(tiny_reproduction), "--data", str(tiny_dataset), "--demonstrator", demo]
    subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--windows", "4,2:0.5", "--hub-k", "3", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    report = json.loads(out.read_text())
    assert report["command"].startswith("python benchmarks/imagine_windows.py --run")
    imagined = json.loads(
        next((tiny_reproduction / "policies" / demo).glob("rhyme-ot/prompts/imagined-ot.json")).read_text()
    )
    assert report["hub_k"] == 3
    for source in ("encoder", "state_oracle", "encoder_csls"):
        assert set(report[source]) == {"4", "2:0.5"}
        assert report[source]["4"]["segments"] == 4 * len(imagined)
        assert report[source]["2:0.5"]["segments"] == 2 * len(imagined)
        for scores in report[source].values():
            assert 0.0 <= scores["episodes_complete"] <= 1.0 and 0.0 <= scores["task_hit_rate"] <= 1.0


def _still(degrees: float) -> np.ndarray:
    """Six identical frames of a unit vector at ``degrees`` in a plane: OT between two such
    sequences is the cosine distance of their vectors."""
    angle = np.deg2rad(degrees)
    return np.tile([np.cos(angle), np.sin(angle), 0.0], (6, 1))


def test_csls_moves_answers_off_a_clip_that_is_nearest_to_every_query():
    from imagined_pairs import ot_answers

    # q0 at 0 deg, q1 at 90; their own clips 50 deg off on the far side, a hub 45 deg from both.
    emb = {"robot/q0": _still(0), "robot/q1": _still(90)}
    emb |= {"play/d/c0": _still(-50), "play/d/c1": _still(140), "play/d/hub": _still(45)}
    clips = ["play/d/c0", "play/d/c1", "play/d/hub"]
    chunks = {"robot/q0": [(0, 6)], "robot/q1": [(0, 6)]}

    def picks(**kw):
        return {
            e: a["segments"][0]["clip_id"] for e, a in ot_answers(emb, clips, chunks, frames=4, **kw).items()
        }

    assert picks() == {"robot/q0": "play:d:hub", "robot/q1": "play:d:hub"}
    assert picks(hub_k=2) == {"robot/q0": "play:d:c0", "robot/q1": "play:d:c1"}
