"""The GIF encoder (render/video.py): one palette per movie, changed rectangles over the previous frame, every
frame kept, the same bytes for the same frames."""

from __future__ import annotations

import numpy as np
import pytest

from pgr2m.errors import InputError
from pgr2m.render.video import GifEncoder, gif_palette, nearest_colour, write_gif


def _decode(path) -> tuple[list[np.ndarray], list[int]]:
    from PIL import Image, ImageSequence

    frames, delays = [], []
    with Image.open(path) as im:
        for f in ImageSequence.Iterator(im):
            frames.append(np.asarray(f.convert("RGB")).astype(int))
            delays.append(f.info.get("duration"))
    return frames, delays


def _movie(n: int = 8, h: int = 30, w: int = 40, colours: int = 6) -> list[np.ndarray]:
    """A square moving over a striped background, ``colours`` stripe colours."""
    rng = np.random.default_rng(3)
    stripes = rng.integers(0, 256, (colours, 3), dtype=np.uint8)
    base = stripes[(np.arange(w) // max(w // colours, 1)) % colours][None].repeat(h, 0)
    out = []
    for t in range(n):
        f = base.copy()
        f[5:12, 2 + 3 * t : 9 + 3 * t] = (250, 20, 20)
        out.append(f)
    return out


def test_few_colours_come_back_exactly_and_the_same_frames_give_the_same_bytes(tmp_path):
    frames = _movie()
    frames.insert(4, frames[3].copy())  # an unchanged frame must stay a frame of its own
    a, b = tmp_path / "a.gif", tmp_path / "b.gif"
    assert write_gif(frames, a, 20.0) == len(frames) == 9
    write_gif([f.copy() for f in frames], b, 20.0)
    assert a.read_bytes() == b.read_bytes()
    decoded, delays = _decode(a)
    assert len(decoded) == 9 and delays == [50] * 9
    for got, want in zip(decoded, frames, strict=True):
        assert np.array_equal(got, want)  # ≤ 255 colours: each has its own palette entry
    data = a.read_bytes()
    assert data[10] & 0x80 and data.count(b"NETSCAPE2.0") == 1  # one global colour table, looping
    # a frame after the first stores only what changed: the square's old and new place
    assert len(data) < 9 * 30 * 40 / 2


def test_a_movie_of_many_colours_is_mapped_to_one_palette_of_its_first_frame(tmp_path):
    h, w = 48, 64
    y, x = np.mgrid[0:h, 0:w]
    first = np.stack((x * 4, y * 5, (x + y) * 2), -1).astype(np.uint8)  # 3072 colours
    frames = [first]
    for t in range(1, 5):
        f = first.copy()
        f[10:20, 5 * t : 5 * t + 10] = (30 * t, 200, 90)
        frames.append(f)
    out = tmp_path / "m.gif"
    write_gif(frames, out, 25.0)
    pal = gif_palette(first)
    assert 200 <= len(pal) <= 255
    decoded, delays = _decode(out)
    assert delays == [40] * 5
    for got, want in zip(decoded, frames, strict=True):
        err = np.abs(got - want)
        assert err.mean() < 5.0 and err.max() < 40
        # every pixel is its colour's nearest palette entry, wherever it is
        expect = pal[nearest_colour(want.reshape(-1, 3), pal)].reshape(want.shape).astype(int)
        assert np.array_equal(got, expect)


def test_bad_gif_input_is_an_input_error_and_leaves_no_file(tmp_path):
    out = tmp_path / "x.gif"
    with pytest.raises(InputError, match="no frames"):
        write_gif([], out, 20.0)
    frames = _movie(3)
    with pytest.raises(InputError, match="expected 40x30"):
        write_gif([frames[0], frames[1][:20]], out, 20.0)
    assert list(tmp_path.iterdir()) == []
    import io

    with pytest.raises(InputError, match="RGB"):
        GifEncoder(io.BytesIO(), 5).add(np.zeros((4, 4), np.uint8))
