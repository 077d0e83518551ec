"""The alignment diagnostics' definitions, on small hand-made embeddings."""

from __future__ import annotations

import numpy as np
import pytest

from training.encoder.diagnostics import (
    centroid_cosine,
    corresponding_frame,
    knn_purity,
    linear_probe_r2,
    paired_match,
    prototype_overlap,
    prototype_span,
)


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_knn_purity_separate_clouds_versus_one_mixed_cloud():
    rng = np.random.default_rng(0)
    a = _unit(rng.normal(size=(300, 16)) + np.eye(16)[0] * 10)
    b = _unit(rng.normal(size=(300, 16)) - np.eye(16)[0] * 10)
    assert knn_purity(a, b, k=10) == 1.0  # two clouds
    mixed = _unit(rng.normal(size=(600, 16)))
    assert abs(knn_purity(mixed[:300], mixed[300:], k=10) - 0.5) < 0.05  # one cloud: chance


def test_centroid_cosine_measures_how_far_apart_the_clouds_sit():
    rng = np.random.default_rng(0)
    noise = rng.normal(scale=0.1, size=(400, 8))
    a = _unit(noise[:200] + np.eye(8)[0])
    assert centroid_cosine(a, _unit(noise[200:] + np.eye(8)[0])) > 0.99  # the same cloud
    assert abs(centroid_cosine(a, _unit(noise[200:] + np.eye(8)[1]))) < 0.05  # orthogonal offsets
    assert centroid_cosine(a, _unit(noise[200:] - np.eye(8)[0])) < -0.99  # opposite sides


def test_prototype_overlap_and_span():
    protos = np.eye(4, 8)  # 4 prototypes spanning the first 4 of 8 dims
    a = np.eye(8)[[0, 0, 1, 1]]  # uses prototypes 0 and 1 equally
    b = np.eye(8)[[1, 1, 2, 3]]  # 1 half the time, 2 and 3 a quarter each
    assert prototype_overlap(a, b, protos) == pytest.approx(0.5)  # min(0.5, 0.5) on prototype 1
    assert prototype_overlap(a, a, protos) == pytest.approx(1.0)
    assert prototype_overlap(np.eye(8)[[0]], np.eye(8)[[3]], protos) == 0.0
    assert prototype_span(a, protos) == pytest.approx(1.0)
    assert prototype_span(np.eye(8)[[5, 6]], protos) == pytest.approx(0.0)
    assert prototype_span(_unit(np.array([[1.0, 0, 0, 0, 1.0, 0, 0, 0]])), protos) == pytest.approx(0.5)


def test_corresponding_frame_maps_by_task_and_fraction():
    robot = [("kettle", 0, 10), ("microwave", 10, 30)]
    demo = [("microwave", 0, 5), ("kettle", 5, 25)]  # other order, other speeds
    assert corresponding_frame(0, robot, demo) == 5  # start of the kettle segment
    assert corresponding_frame(5, robot, demo) == 15  # half way through it (5 + 0.5 * 19, rounded)
    assert corresponding_frame(10, robot, demo) == 0  # the microwave starts the demo
    assert corresponding_frame(30, robot, demo) is None  # past every segment
    assert corresponding_frame(3, robot, [("light switch", 0, 9)]) is None  # a task the demo lacks


def test_paired_match_counts_the_own_pair_within_the_window():
    rng = np.random.default_rng(0)
    segs = [("kettle", 0, 20)]
    # Pair i's demo frame t has robot frame t's embedding: a perfect match everywhere.
    robot = [(_unit(rng.normal(size=(20, 64))), segs) for _ in range(2)]
    demo = [(robot[0][0].copy(), segs), (robot[1][0].copy(), segs)]
    assert paired_match(robot, demo, window=0) == 1.0
    # Swap the demonstrator episodes: every nearest frame is in the wrong pair.
    assert paired_match(robot, demo[::-1], window=8) == 0.0
    # Shift pair 0's demo by 3 frames: a miss at window 2, a hit at window 3.
    shifted = [(np.roll(demo[0][0], 3, axis=0), segs), demo[1]]
    assert paired_match(robot, shifted, window=2) == pytest.approx(20 / 40)  # only pair 1 matches
    assert paired_match(robot, shifted, window=3) == pytest.approx((17 + 20) / 40)  # 3 frames wrapped round
    with pytest.raises(ValueError, match="as many paired"):
        paired_match(robot, demo[:1])


def test_linear_probe_r2_reads_a_linear_target_and_not_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 8))
    y = np.stack([x @ rng.normal(size=8), rng.normal(size=2000), 0.5 * x[:, 0] + rng.normal(size=2000)], 1)
    r2 = linear_probe_r2(x, y, ridge=1e-4)
    assert r2[0] > 0.99  # an exact linear map
    assert abs(r2[1]) < 0.02  # independent noise: nothing to explain
    assert 0.15 < r2[2] < 0.25  # a quarter of the variance (0.25 / 1.25 = 0.2)
    # fit on one set, scored on another: the same map transfers, a shifted one does not
    x2 = rng.normal(size=(500, 8))
    w = rng.normal(size=(8, 1))
    assert linear_probe_r2(x, x @ w, ridge=1e-6, scored=(x2, x2 @ w))[0] > 0.999
    assert linear_probe_r2(x, x @ w, ridge=1e-6, scored=(x2, -(x2 @ w)))[0] < -3


def test_clip_separability_is_leave_one_out_ot_among_one_embodiments_clips():
    from training.encoder.evaluate import clip_separability

    rng = np.random.default_rng(0)
    tasks = [frozenset({"kettle"}), frozenset({"microwave"}), frozenset({"light switch"})]
    directions = _unit(rng.normal(size=(3, 16)))
    labels = [tasks[i % 3] for i in range(12)]
    # every clip of a task near its task's direction: each clip's nearest other clip shares its task
    apart = _unit(np.stack([directions[i % 3] + rng.normal(scale=0.05, size=(10, 16)) for i in range(12)]))
    assert clip_separability(apart, labels) == 1.0
    # all clips from one cloud whatever their task: a clip never counts itself, so about chance (1/3)
    alike = _unit(rng.normal(size=(12, 10, 16)) * 0.05 + directions[0])
    assert clip_separability(alike, labels) < 0.7
