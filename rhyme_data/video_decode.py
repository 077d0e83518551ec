"""Videos (uploaded, or imported from a folder) -> uint8 frames ``[T, S, S, 3]`` at the encoder's input size.

One decoder for the service's uploads (``server/uploads.py``) and ``rhyme data
import-videos``, so a video gives the same frames whichever way it comes in.

Accepted containers, recognised from their first bytes (the file name is only used in
messages): MP4/MOV (``ftyp``), WebM/Matroska (EBML), AVI, GIF (decoded by PyAV), and
``.npz`` (an array ``frames``) or ``.npy`` of uint8 ``[T, H, W, 3]``. Each frame is
centre-cropped to a square and resized to ``size`` (frames already that size are kept
bit-exact, so dataset frames embed exactly as in training). Containers are resampled to
``fps`` by their timestamps (the 12.5 Hz control rate the encoder saw); arrays are taken
as they are. Every problem raises ``VideoError`` with the HTTP status it maps to.

Cost is bounded before the work, not after it: the container is demuxed first (cheap:
no decoding) and refused when its packets x frame size exceed ``max_decoded_pixels`` or
``max_decoded_frames``, whatever the resampling would keep; decoding is single-threaded
and stops at ``max_decode_cpu_s`` of this thread's CPU time; only the frames the 1/fps
grid keeps are scaled. So a small file that expands to a huge canvas or thousands of
frames (a decode bomb) costs a demux pass, not seconds of scaling.
"""

from __future__ import annotations

import io
import time
import zipfile
from dataclasses import dataclass

import numpy as np
from PIL import Image

from sim.constants import CONTROL_HZ

FRAMES_KEY = "frames"


class VideoError(ValueError):
    """A bad upload; ``status`` is the HTTP status the service answers with."""

    def __init__(self, message: str, status: int = 422) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class VideoLimits:
    max_bytes: int = 32 * 1024 * 1024
    max_frames: int = 1500
    max_side: int = 4096
    max_decoded_bytes: int = 512 * 1024 * 1024  # raw frames an .npz/.npy may expand to
    max_decoded_frames: int = 6000  # frames a container may hold, before resampling
    max_decoded_pixels: int = 1 << 30  # sum of width x height over those frames (~500 full-HD)
    max_decode_cpu_s: float = 5.0  # CPU seconds of decoding (one thread) per upload
    fps: float = CONTROL_HZ  # 0 keeps every decoded frame


def sniff(data: bytes) -> str | None:
    """The container kind from the magic bytes, or None."""
    head = data[:16]
    if head[4:8] in (b"ftyp", b"moov", b"mdat", b"wide", b"free", b"skip"):
        return "mp4"
    if head.startswith(b"\x1a\x45\xdf\xa3"):
        return "webm"
    if head.startswith((b"GIF87a", b"GIF89a")):
        return "gif"
    if head.startswith(b"RIFF") and head[8:12] == b"AVI ":
        return "avi"
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return "npz"
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    return None


def _not_a_video(data: bytes, filename: str | None) -> VideoError:
    name = f" {filename!r}" if filename else ""
    head = data[:16]
    if head.startswith(b"\x89PNG") or head.startswith(b"\xff\xd8\xff"):
        what = "a single image (PNG/JPEG)"
    elif head.lstrip()[:1] in (b"{", b"["):
        what = "JSON text (send embeddings as application/json instead)"
    else:
        what = f"unrecognised content (first bytes {head[:8].hex()})"
    return VideoError(
        f"the upload{name} is not a video: {what}; expected MP4, WebM, AVI, GIF, "
        f"or an .npz with a uint8 array '{FRAMES_KEY}' [T, H, W, 3]",
        status=415,
    )


def fit_frame(frame: np.ndarray, size: int) -> np.ndarray:
    """Centre-crop ``[H, W, 3]`` to a square and resize it to ``size`` x ``size`` (antialiased)."""
    h, w = frame.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    square = frame[top : top + side, left : left + side]
    if side == size:
        return np.ascontiguousarray(square)
    return np.asarray(Image.fromarray(square).resize((size, size), Image.BILINEAR))


def decode_video(
    data: bytes, size: int, limits: VideoLimits | None = None, filename: str | None = None
) -> np.ndarray:
    """Decode an upload into uint8 ``[T, size, size, 3]``; raises ``VideoError``."""
    limits = limits or VideoLimits()
    if len(data) > limits.max_bytes:
        raise VideoError(
            f"the video file is {len(data)} bytes; the limit is {limits.max_bytes} bytes", status=413
        )
    if not data:
        raise VideoError("the video file is empty (0 bytes)")
    kind = sniff(data)
    if kind is None:
        raise _not_a_video(data, filename)
    if kind in ("npz", "npy"):
        frames = _read_array(data, kind, limits)
        out = np.stack([fit_frame(f, size) for f in frames])
    else:
        out = _decode_container(data, kind, size, limits)
    return out


# -- arrays ------------------------------------------------------------------------------


def _check_header(shape: tuple[int, ...], dtype: np.dtype, limits: VideoLimits) -> None:
    if dtype != np.uint8:
        raise VideoError(f"'{FRAMES_KEY}' must be uint8 (0-255 RGB), got {dtype}")
    if len(shape) != 4 or shape[-1] != 3:
        raise VideoError(f"'{FRAMES_KEY}' must have shape [T, H, W, 3] (RGB), got {list(shape)}")
    if any(not isinstance(d, int) or d < 0 for d in shape):
        raise VideoError(f"'{FRAMES_KEY}' has an invalid shape {list(shape)}")
    t, h, w, _ = shape
    if t == 0:
        raise VideoError("the video has zero frames")
    if h == 0 or w == 0:
        raise VideoError(f"the frames are empty ({h} x {w} pixels)")
    if t > limits.max_frames:
        raise VideoError(f"the video has {t} frames; the limit is {limits.max_frames}", status=413)
    if max(h, w) > limits.max_side:
        raise VideoError(f"frames are {w} x {h}; the limit is {limits.max_side} pixels a side", status=413)
    if t * h * w * 3 > limits.max_decoded_bytes:
        raise VideoError(
            f"the frames expand to {t * h * w * 3} bytes; the limit is {limits.max_decoded_bytes}", status=413
        )


def _read_npy(fh: io.BufferedIOBase, limits: VideoLimits) -> np.ndarray:
    # Read the header first so that a bad or huge array is refused before it is allocated.
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    except Exception as exc:  # numpy's header parser raises several kinds on crafted input
        raise VideoError(f"'{FRAMES_KEY}' is not a readable .npy array: {exc}") from None
    if not isinstance(shape, tuple):
        raise VideoError(f"'{FRAMES_KEY}' has an invalid shape {shape!r}")
    _check_header(shape, np.dtype(dtype), limits)
    count = int(np.prod(shape))
    raw = fh.read(count)
    if len(raw) != count:
        raise VideoError(f"'{FRAMES_KEY}' is truncated: {len(raw)} of {count} bytes")
    arr = np.frombuffer(raw, dtype=np.uint8)
    return arr.reshape(shape[::-1]).transpose(3, 2, 1, 0) if fortran else arr.reshape(shape)


def _read_array(data: bytes, kind: str, limits: VideoLimits) -> np.ndarray:
    if kind == "npy":
        return _read_npy(io.BytesIO(data), limits)
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise VideoError(f"the .npz archive is corrupt: {exc}") from None
    with archive:
        members = {n.removesuffix(".npy"): n for n in archive.namelist()}  # numpy adds ".npy"
        if FRAMES_KEY not in members:
            raise VideoError(
                f"the .npz has no array '{FRAMES_KEY}' (it holds {sorted(members)[:10]}); "
                f"save the video as np.savez(file, {FRAMES_KEY}=uint8 [T, H, W, 3])"
            )
        try:
            with archive.open(members[FRAMES_KEY]) as fh:
                return _read_npy(fh, limits)
        except VideoError:
            raise
        except Exception as exc:  # zipfile/zlib raise many kinds on a crafted archive
            raise VideoError(f"the .npz archive is corrupt: {exc}") from None


# -- containers (PyAV) -------------------------------------------------------------------


def _fit_av(frame: object, size: int) -> np.ndarray:
    """``fit_frame`` for a decoded frame, scaled by swscale first (~10x faster than PIL on big frames)."""
    w, h = frame.width, frame.height  # type: ignore[attr-defined]
    if w == h == size:
        return frame.to_ndarray(format="rgb24")  # type: ignore[attr-defined]
    short = min(w, h)
    w2, h2 = max(size, round(w * size / short)), max(size, round(h * size / short))
    mode = "AREA" if short > size else "BILINEAR"
    scaled = frame.reformat(width=w2, height=h2, format="rgb24", interpolation=mode)  # type: ignore[attr-defined]
    return fit_frame(scaled.to_ndarray(), size)


def _prescan(container: object, stream: object, kind: str, limits: VideoLimits) -> None:
    """Refuse, from the demuxed packets alone, a container whose decoding would exceed the budgets."""
    w, h = stream.codec_context.width, stream.codec_context.height  # type: ignore[attr-defined]
    if max(w, h) > limits.max_side:
        raise VideoError(f"frames are {w} x {h}; the limit is {limits.max_side} pixels a side", status=413)
    packets = sum(1 for p in container.demux(stream) if p.size)  # type: ignore[attr-defined]
    if packets > limits.max_decoded_frames:
        raise VideoError(
            f"the {kind} file holds {packets} frames before resampling; the limit is "
            f"{limits.max_decoded_frames}",
            status=413,
        )
    if packets * w * h > limits.max_decoded_pixels:
        raise VideoError(
            f"the {kind} file would decode to {packets} frames of {w} x {h} "
            f"({packets * w * h} pixels); the limit is {limits.max_decoded_pixels} pixels",
            status=413,
        )


def _decode_container(data: bytes, kind: str, size: int, limits: VideoLimits) -> np.ndarray:
    import av

    frames: list[np.ndarray] = []
    period = 1.0 / limits.fps if limits.fps > 0 else 0.0

    def emit(frame: object) -> None:
        frames.append(_fit_av(frame, size))
        if len(frames) > limits.max_frames:
            rate = f" at {limits.fps:g} fps" if period else ""
            raise VideoError(
                f"the video has more than {limits.max_frames} frames{rate} (the limit)", status=413
            )

    # Sample-and-hold onto a 1/fps grid: each tick gets the latest frame shown at that time,
    # so 30 fps phone videos are thinned and GIFs with merged (long) frames are filled in.
    # Only the frames a tick keeps are scaled (the costly step for big frames).
    held: object | None = None
    start: float | None = None
    ticks = 0
    decoded_pixels = 0
    try:
        with av.open(io.BytesIO(data), mode="r") as probe:
            if not probe.streams.video:
                raise VideoError(f"the {kind} file holds no video stream")
            _prescan(probe, probe.streams.video[0], kind, limits)
        with av.open(io.BytesIO(data), mode="r") as container:  # reopened: demuxing consumed it
            stream = container.streams.video[0]
            stream.thread_count = 1  # one thread per upload: the CPU budget below is exact
            cpu0 = time.thread_time()
            for frame in container.decode(stream):
                if max(frame.width, frame.height) > limits.max_side:  # the size can change mid-stream
                    raise VideoError(
                        f"frames are {frame.width} x {frame.height}; the limit is {limits.max_side} pixels a side",
                        status=413,
                    )
                decoded_pixels += frame.width * frame.height
                if decoded_pixels > limits.max_decoded_pixels:
                    raise VideoError(
                        f"the {kind} video decodes to more than {limits.max_decoded_pixels} pixels (the limit)",
                        status=413,
                    )
                if time.thread_time() - cpu0 > limits.max_decode_cpu_s:
                    raise VideoError(
                        f"decoding the {kind} video took more than {limits.max_decode_cpu_s:g} CPU seconds "
                        "(the limit); send it shorter, smaller or at a lower frame rate",
                        status=413,
                    )
                t = frame.time
                if not period or t is None:
                    emit(frame)
                    continue
                start = t if start is None else start
                while held is not None and ticks * period < t - start - 1e-3:
                    emit(held)
                    ticks += 1
                held = frame
            if held is not None:
                emit(held)
    except VideoError:
        raise
    except (av.error.FFmpegError, ValueError, IndexError, OverflowError, MemoryError) as exc:
        raise VideoError(f"could not decode the {kind} video: {exc}") from None
    if not frames:
        raise VideoError(f"the {kind} video has zero frames")
    return np.stack(frames)
