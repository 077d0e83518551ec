"""Write frame arrays as MP4 (PyAV, H.264) or GIF (imageio)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.constants import CONTROL_HZ


def upscale(frames: np.ndarray, scale: int) -> np.ndarray:
    """Nearest-neighbour upscaling of ``[T, H, W, 3]`` frames (64 px is small to watch)."""
    return frames if scale == 1 else frames.repeat(scale, axis=1).repeat(scale, axis=2)


def write_video(
    path: str | Path, frames: np.ndarray, fps: float = CONTROL_HZ, scale: int = 1, crf: int | None = None
) -> Path:
    """uint8 ``[T, H, W, 3]`` as H.264 MP4 (yuv420p; ``crf``: x264's quality, lower is closer) or GIF."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames must be non-empty uint8 [T, H, W, 3], got {frames.dtype} {frames.shape}")
    frames = upscale(frames, scale)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        import imageio.v3 as iio

        iio.imwrite(path, frames, duration=1000.0 / fps, loop=0)
        return path
    from fractions import Fraction

    import av

    h, w = (
        frames.shape[1] - frames.shape[1] % 2,
        frames.shape[2] - frames.shape[2] % 2,
    )  # yuv420 needs even sizes
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        if crf is not None:
            stream.options = {"crf": str(int(crf))}
        for frame in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame[:h, :w], format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path
