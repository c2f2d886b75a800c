"""0-1 curvature maps and their PNG files (no bpy)."""

import numpy as np
import pytest

from caustic_addon.core import curvature_maps as M


def test_normalise_maps_the_stated_range():
    h = np.array([-3.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0, np.nan])
    assert np.allclose(M.normalise(h, 1.0), [0, 0, 0.25, 0.5, 0.75, 1, 1, 0.5])
    assert np.allclose(M.normalise(h, 1.0, "convexity"), [0, 0, 0, 0, 0.5, 1, 1, 0])
    assert np.allclose(M.normalise(h, 1.0, "concavity"), [1, 1, 0.5, 0, 0, 0, 0, 0])
    filled = np.array([True] * 7 + [False])
    assert M.normalise(h, 2.0, filled=filled)[-1] == 0.5 and M.normalise(h, 2.0)[4] == 0.625
    assert M.curvature_range(radius=0.002) == pytest.approx(500.0)
    with pytest.raises(ValueError, match="one of them"):
        M.curvature_range(1.0, 2.0)
    with pytest.raises(ValueError, match="positive"):
        M.curvature_range(radius=-1.0)
    with pytest.raises(ValueError, match="unknown map"):
        M.normalise(h, 1.0, "cavity")


@pytest.mark.parametrize("bits", [8, 16])
def test_png_round_trip_rows_and_text(tmp_path, bits):
    rng = np.random.default_rng(0)
    img = rng.random((5, 7))
    path = M.write_png(tmp_path / "m.png", img, bits, {"caustic:range": "500", "Description": "H 0.5 flat"})
    back = M.read_png(path)
    step = 1 / (255 if bits == 8 else 65535)
    assert back.shape == (5, 7) and np.abs(back - img).max() <= step / 2 + 1e-12
    assert M.read_png_text(path) == {"caustic:range": "500", "Description": "H 0.5 flat"}
    raw = open(path, "rb").read()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n" and raw[24] == bits  # IHDR bit depth
    # the file's first row is the top of the texture (v = 1): the last row of the array
    first = np.frombuffer(__import__("zlib").decompress(raw[raw.index(b"IDAT") + 4 : -16]), np.uint8)
    top = first[1 : 1 + (7 if bits == 8 else 14)]
    want = np.round(img[-1] * (255 if bits == 8 else 65535)).astype(">u1" if bits == 8 else ">u2")
    assert np.array_equal(top.view(want.dtype), want)


def test_png_refuses_what_it_cannot_write(tmp_path):
    with pytest.raises(ValueError, match="8 or 16"):
        M.write_png(tmp_path / "a.png", np.zeros((2, 2)), 12)
    with pytest.raises(ValueError, match="height, width"):
        M.write_png(tmp_path / "a.png", np.zeros((2, 2, 3)))
    with pytest.raises(OSError, match="does not exist"):
        M.write_png(tmp_path / "no" / "a.png", np.zeros((2, 2)))
