"""Seconds per encoder training step at the ``small`` preset's scale and towards the
reference's, and what each speed-up buys, as ratios against a baseline in the same run.

Synthetic videos (uniform noise: the cost does not depend on the pixels) of the size each
configuration reads, 2 torch threads, the mean of ``--steps`` steps after one warm-up step.

Configurations: ``small`` (64 px frames, 56 crop, 3 x 3 map), ``feature-map`` (10 x 10 at
64 px), ``resolution`` (128 px frames, 124 resize, 112 crop, 10 x 10), ``transformer`` (8 x
256), ``batch`` (8 + 8 sequences x 64 frames), ``paper`` (the reference's frames and
transformer at the small batch). Speed-ups, each against the step as it was (``before``:
frames resized every step, float crops, contiguous convolutions), at ``small`` and at
``resolution``:

* ``resize once``: frames resized to ``resize`` at load, cropped as uint8 (``augment_frames``);
* ``+ channels-last``: the CNN in channels-last memory format (the trainer's default);
* ``+ bf16 autocast``: the CNN under ``torch.autocast("cpu", torch.bfloat16)``;
* ``+ torch.compile``: the CNN compiled (inductor).

    python benchmarks/bench_encoder_step.py --out runs/bench/encoder-step.json
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from training.encoder.config import preset
from training.encoder.data import TrainingData, VideoSet
from training.encoder.model import FrameCNN
from training.encoder.trainer import EncoderTrainer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from encoder_scale import FACTORS, REFERENCE_FRAMES  # noqa: E402

# The factor study's one-change configurations (their cost per step; steps and the paired
# loss aside), plus the reference's frames and transformer together: name -> (frame px, overrides).
CONFIGS: dict[str, tuple[int, dict[str, Any]]] = {
    name: (128 if "resize" in FACTORS[name] else 64, FACTORS[name])
    for name in ("small", "feature-map", "resolution", "transformer", "batch")
}
CONFIGS["paper"] = (128, {**REFERENCE_FRAMES, **FACTORS["transformer"]})
PLAIN_FORWARD = FrameCNN.forward


def _contiguous_forward(self: FrameCNN, images: torch.Tensor) -> torch.Tensor:
    """The CNN before channels-last (its convolutions' weights turned back too)."""
    return self.proj(self.conv(images.contiguous()).flatten(1))


def _videos(n: int, frames: int, size: int, seed: int) -> VideoSet:
    rng = np.random.default_rng(seed)
    out = VideoSet()
    for i in range(n):
        out.names.append(f"v/{i}")
        out.videos.append(rng.integers(0, 256, (frames, size, size, 3), dtype=np.uint8))
    return out


def seconds_per_step(
    size: int, overrides: dict[str, Any], steps: int, *, resize_once: bool, channels_last: bool, cnn=None
) -> float:
    cfg = preset("small", threads=2, **overrides)
    frame_px = cfg.resize if resize_once else size  # resized at load, or every step
    data = TrainingData(_videos(8, 200, frame_px, 0), _videos(8, 80, frame_px, 1), "synthetic")
    FrameCNN.forward = PLAIN_FORWARD if channels_last else _contiguous_forward
    try:
        trainer = EncoderTrainer(cfg, data)
        if not channels_last:
            trainer.model.cnn.conv.to(memory_format=torch.contiguous_format)
        if cnn is not None:
            cnn(trainer)
        trainer.train_step()  # warm-up (and compilation)
        start = time.perf_counter()
        for _ in range(steps):
            trainer.train_step()
        return (time.perf_counter() - start) / steps
    finally:
        FrameCNN.forward = PLAIN_FORWARD


def _bf16(trainer: EncoderTrainer) -> None:
    inner = trainer.model.cnn.forward

    def forward(images: torch.Tensor) -> torch.Tensor:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return inner(images).float()

    trainer.model.cnn.forward = forward


def _compiled(trainer: EncoderTrainer) -> None:
    trainer.model.cnn.forward = torch.compile(trainer.model.cnn.forward)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--only", action="append", choices=list(CONFIGS), help="Only these configurations.")
    ap.add_argument("--skip-speedups", action="store_true")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    torch.set_num_threads(2)
    result: dict[str, Any] = {"cpus": os.cpu_count(), "threads": 2, "steps": args.steps, "configs": {}}
    for name in args.only or list(CONFIGS):
        size, overrides = CONFIGS[name]
        s = seconds_per_step(size, overrides, args.steps, resize_once=True, channels_last=True)
        result["configs"][name] = {"frame_px": size, "seconds_per_step": round(s, 3)}
        print(f"{name}: {s:.3f} s/step", flush=True)
    if not args.skip_speedups:
        result["speedups"] = {}
        for name in ("small", "resolution"):
            size, overrides = CONFIGS[name]
            rows: dict[str, Any] = {}
            variants = [
                ("before", dict(resize_once=False, channels_last=False)),
                ("resize once", dict(resize_once=True, channels_last=False)),
                ("+ channels-last", dict(resize_once=True, channels_last=True)),
                ("+ bf16 autocast", dict(resize_once=True, channels_last=True, cnn=_bf16)),
                ("+ torch.compile", dict(resize_once=True, channels_last=True, cnn=_compiled)),
            ]
            for label, kw in variants:
                try:
                    steps = 2 if "bf16" in label else args.steps
                    rows[label] = {
                        "seconds_per_step": round(seconds_per_step(size, overrides, steps, **kw), 3)
                    }
                except Exception as exc:  # a speed-up this machine cannot run is a result too
                    rows[label] = {"error": f"{type(exc).__name__}: {str(exc)[:300]}"}
                print(f"{name} {label}: {rows[label]}", flush=True)
            base = rows["before"]["seconds_per_step"]
            for row in rows.values():
                if "seconds_per_step" in row:
                    row["speedup"] = round(base / row["seconds_per_step"], 2)
            result["speedups"][name] = rows
    result["loadavg_at_end"] = list(os.getloadavg())
    result["command"] = "python benchmarks/bench_encoder_step.py " + shlex.join(sys.argv[1:])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
