"""rhyme_data.video_decode: real PyAV/imageio files in, uint8 frames at the encoder's size out; bad uploads named."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from rhyme_data.video import write_video
from rhyme_data.video_decode import VideoError, VideoLimits, decode_video, fit_frame, sniff


def _frames(t: int = 40, h: int = 64, w: int = 64, seed: int = 0) -> np.ndarray:
    """A smooth moving square on a gradient (compresses well, so lossy codecs stay close)."""
    rng = np.random.default_rng(seed)
    base = np.zeros((t, h, w, 3), dtype=np.uint8)
    base[..., 0] = np.linspace(40, 200, w, dtype=np.uint8)[None, None, :]
    base[..., 2] = int(rng.integers(60, 120))
    for k in range(t):
        p = (k * 2) % (min(h, w) - 16)
        base[k, p : p + 16, p : p + 16] = 230
    return base


def _npz(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@pytest.fixture(scope="module")
def clip() -> np.ndarray:
    return _frames()


@pytest.mark.parametrize("suffix", [".mp4", ".gif", ".webm"])
def test_containers_decode_to_the_frames_they_hold(tmp_path: Path, clip: np.ndarray, suffix: str) -> None:
    path = tmp_path / f"clip{suffix}"
    if suffix == ".webm":
        iio.imwrite(path, clip, plugin="pyav", codec="libvpx-vp9", fps=12.5)
    else:
        write_video(path, clip, fps=12.5)
    data = path.read_bytes()
    out = decode_video(data, 64)
    assert out.dtype == np.uint8 and out.shape == clip.shape
    # Lossy codecs: close on average, not bit-exact.
    assert np.abs(out.astype(int) - clip.astype(int)).mean() < 6


def test_kind_comes_from_the_bytes_not_the_name(tmp_path: Path, clip: np.ndarray) -> None:
    path = write_video(tmp_path / "clip.mp4", clip)
    data = path.read_bytes()
    assert sniff(data) == "mp4"
    # The same bytes under a misleading name still decode as MP4.
    assert decode_video(data, 64, filename="notes.txt").shape == clip.shape
    assert sniff(_npz(frames=clip)) == "npz" and sniff(b"GIF89a....") == "gif"


def test_npz_is_bit_exact_and_npy_works(clip: np.ndarray) -> None:
    np.testing.assert_array_equal(decode_video(_npz(frames=clip), 64), clip)
    buf = io.BytesIO()
    np.save(buf, clip)
    np.testing.assert_array_equal(decode_video(buf.getvalue(), 64), clip)
    buf = io.BytesIO()
    np.savez_compressed(buf, frames=clip, other=np.zeros(3))
    np.testing.assert_array_equal(decode_video(buf.getvalue(), 64), clip)
    # Fortran order comes back in the right layout.
    buf = io.BytesIO()
    np.save(buf, np.asfortranarray(clip))
    np.testing.assert_array_equal(decode_video(buf.getvalue(), 64), clip)


def test_frames_are_centre_cropped_then_resized() -> None:
    # 80 x 120 frame: a red 20-px band left and right, the centre square green.
    frame = np.zeros((80, 120, 3), dtype=np.uint8)
    frame[:, :20, 0] = 255
    frame[:, 100:, 0] = 255
    frame[:, 20:100, 1] = 255
    out = fit_frame(frame, 40)
    assert out.shape == (40, 40, 3)
    assert out[..., 0].max() == 0 and out[..., 1].min() == 255  # the bands were cropped away
    video = np.repeat(frame[None], 5, axis=0)
    assert decode_video(_npz(frames=video), 32).shape == (5, 32, 32, 3)


def test_container_frames_are_centre_cropped_too(tmp_path: Path) -> None:
    frame = np.zeros((96, 160, 3), dtype=np.uint8)  # a 32-px red band either side of a green square
    frame[:, :32, 0] = 255
    frame[:, 128:, 0] = 255
    frame[:, 32:128, 1] = 255
    path = write_video(tmp_path / "wide.mp4", np.repeat(frame[None], 6, axis=0))
    out = decode_video(path.read_bytes(), 48)
    assert out.shape == (6, 48, 48, 3)
    assert out[..., 0].mean() < 20 and out[..., 1].mean() > 200  # only the green centre is left


def test_high_frame_rate_is_resampled_to_the_control_rate(tmp_path: Path) -> None:
    frames = _frames(t=90, h=96, w=128)  # 3 s at 30 fps, not square
    path = tmp_path / "fast.mp4"
    iio.imwrite(path, frames, plugin="pyav", codec="libx264", fps=30)
    out = decode_video(path.read_bytes(), 64)
    assert out.shape[1:] == (64, 64, 3)
    assert abs(len(out) - 3 * 12.5) <= 2
    keep_all = decode_video(path.read_bytes(), 64, VideoLimits(fps=0))
    assert len(keep_all) == 90


def test_gif_with_merged_frames_keeps_its_timing(tmp_path: Path) -> None:
    frames = _frames(t=20)
    frames[5:10] = frames[5]  # identical frames: the GIF writer merges them into one long frame
    path = write_video(tmp_path / "still.gif", frames)
    assert len(iio.imread(path)) < 20
    assert len(decode_video(path.read_bytes(), 64)) == 20


def _error(data: bytes, size: int = 64, limits: VideoLimits | None = None) -> VideoError:
    with pytest.raises(VideoError) as info:
        decode_video(data, size, limits)
    return info.value


def test_not_a_video_is_415_and_says_what_it_looks_like() -> None:
    e = _error(b"hello, this is text and not a video")
    assert e.status == 415 and "not a video" in str(e)
    png = io.BytesIO()
    iio.imwrite(png, _frames(t=1)[0], extension=".png")
    e = _error(png.getvalue())
    assert e.status == 415 and "single image" in str(e)
    e = _error(b'{"embeddings": [[1, 0]]}')
    assert e.status == 415 and "JSON" in str(e)
    e = _error(b"")
    assert e.status == 422 and "empty" in str(e)


def test_array_uploads_with_the_wrong_contents_are_named(clip: np.ndarray) -> None:
    e = _error(_npz(frames=clip[:0]))
    assert e.status == 422 and "zero frames" in str(e)
    e = _error(_npz(frames=clip.astype(np.float32)))
    assert e.status == 422 and "uint8" in str(e) and "float32" in str(e)
    e = _error(_npz(frames=clip[..., 0]))
    assert e.status == 422 and "[T, H, W, 3]" in str(e)
    e = _error(_npz(video=clip))
    assert e.status == 422 and "no array 'frames'" in str(e) and "video" in str(e)
    e = _error(b"PK\x03\x04 this zip is broken")
    assert e.status == 422 and "corrupt" in str(e)


def test_truncated_or_garbled_container_is_422(tmp_path: Path, clip: np.ndarray) -> None:
    data = write_video(tmp_path / "clip.mp4", clip).read_bytes()
    e = _error(data[:600])
    assert e.status == 422 and "could not decode" in str(e)


def test_limits_on_size_frames_and_decoded_bytes(tmp_path: Path, clip: np.ndarray) -> None:
    data = write_video(tmp_path / "clip.mp4", clip).read_bytes()
    e = _error(data, limits=VideoLimits(max_bytes=len(data) - 1))
    assert e.status == 413 and "limit" in str(e)
    e = _error(data, limits=VideoLimits(max_frames=10))
    assert e.status == 413 and "10 frames" in str(e)
    e = _error(_npz(frames=clip), limits=VideoLimits(max_frames=10))
    assert e.status == 413 and "40 frames" in str(e)
    e = _error(_npz(frames=clip), limits=VideoLimits(max_side=32))
    assert e.status == 413 and "pixels a side" in str(e)


def test_huge_array_headers_are_refused_before_allocation() -> None:
    # A tiny .npz whose header claims 100000 full-HD frames (~600 GB): refused from the header.
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "|u1", "fortran_order": False, "shape": (100000, 1080, 1920, 3)}
    )
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("frames.npy", b"\x93NUMPY\x01\x00" + header.getvalue()[8:] + b"\x00" * 64)
    e = _error(buf.getvalue(), limits=VideoLimits(max_frames=200_000, max_side=4096))
    assert e.status == 413 and "expand to" in str(e)


# -- hostile uploads: made here, not committed --------------------------------------------


def _gif_bomb(side: int = 4096, updates: int = 1000) -> bytes:
    """A ~20 KB GIF: a ``side`` x ``side`` canvas and ``updates`` one-pixel frames 10 ms apart."""
    out = bytearray(
        b"GIF89a" + side.to_bytes(2, "little") * 2 + bytes([0x80, 0, 0]) + b"\x00\x00\x00\xff\xff\xff"
    )
    frame = (
        b"\x21\xf9\x04\x04\x01\x00\x00\x00"  # graphic control: keep the canvas, 10 ms
        + b"\x2c"
        + b"\x00\x00" * 2
        + b"\x01\x00" * 2
        + b"\x00"  # a 1 x 1 image at the origin
        + b"\x02\x02\x44\x01\x00"  # LZW: clear, index 0, end
    )
    out += frame * updates
    return bytes(out + b"\x3b")


def test_a_gif_bomb_is_refused_from_its_packets_before_any_decoding() -> None:
    data = _gif_bomb()
    assert len(data) < 30_000
    e = _error(data)
    assert e.status == 413 and "would decode to 1000 frames of 4096 x 4096" in str(e)


def test_a_small_canvas_gif_of_many_updates_still_decodes() -> None:
    out = decode_video(_gif_bomb(side=64, updates=50), 64)
    assert out.shape[1:] == (64, 64, 3) and 1 <= len(out) <= 50


def test_frames_before_resampling_and_decode_cpu_are_budgeted(tmp_path: Path) -> None:
    fast = write_video(tmp_path / "fast.mp4", _frames(t=120), fps=240).read_bytes()
    assert len(decode_video(fast, 64)) <= 8  # 0.5 s at 12.5 Hz
    e = _error(fast, limits=VideoLimits(max_decoded_frames=100))
    assert e.status == 413 and "120 frames before resampling" in str(e)
    e = _error(fast, limits=VideoLimits(max_decoded_pixels=100 * 64 * 64))
    assert e.status == 413 and "pixels" in str(e)
    e = _error(fast, limits=VideoLimits(max_decode_cpu_s=0.0))
    assert e.status == 413 and "CPU seconds" in str(e)


def _npy_with_header(shape: object, descr: str = "|u1") -> bytes:
    header = io.BytesIO()
    d = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    d += b" " * (-(len(d) + 11) % 64) + b"\n"
    header.write(b"\x93NUMPY\x01\x00" + len(d).to_bytes(2, "little") + d)
    return header.getvalue() + b"\x00" * 64


@pytest.mark.parametrize(
    "data",
    [
        _npy_with_header((-1, 8, 8, 3)),
        _npy_with_header((2, -8, 8, 3)),
        _npy_with_header("not a shape"),
        b"\x93NUMPY\x01\x00\x10\x00{'descr': |u1}   \n",
        b"\x93NUMPY\x09\x00garbage",
    ],
)
def test_crafted_npy_headers_are_422_not_500(data: bytes) -> None:
    assert _error(data).status == 422


def test_npz_members_are_found_with_or_without_the_npy_suffix(clip: np.ndarray) -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("frames", _npy_with_header(clip.shape)[:-64] + clip.tobytes())
    assert decode_video(buf.getvalue(), 64).shape == clip.shape
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("frames.npy", b"\x93NUMPY" + b"\xff" * 200)
    raw = bytearray(buf.getvalue())
    raw[60:80] = b"\x00" * 20  # corrupt the deflate stream
    assert _error(bytes(raw)).status == 422
