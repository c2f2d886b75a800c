"""Curvature maps as texture artists plug them in: float EXR and 0-1 PNG maps with their range.

* :func:`normalise`: a curvature (H by default, in 1/m) mapped to 0..1 at a stated range ``c``
  (1/m; or as the radius r of a sphere whose H is the range, c = 1/r):

  - ``"curvature"``: 0.5 + 0.5 clip(H / c, -1, 1): 0.5 flat, 1 convex at c or more, 0 concave
    (the map Substance, Marmoset and xNormal bake, for edge wear and cavity dirt alike);
  - ``"convexity"``: clip(H / c, 0, 1), 0 flat and concave;
  - ``"concavity"``: clip(-H / c, 0, 1), 0 flat and convex.

  Texels with no value (outside the islands and the margin) get 0.5 / 0 / 0.
* :func:`write_png`: 8- or 16-bit grey PNG written with zlib (no imaging library), its first row
  the top of the texture (v = 1), with the range and the mapping in ``tEXt`` chunks
  (``caustic:range``, ``caustic:quantity``, ``caustic:mapping``, ...) that image viewers and
  :func:`read_png_text` show.
* :func:`exr_channels` and :data:`EXR_NOTE`: every float channel the bake made (H, K, k1, k2,
  d1.xyz, d2.xyz, A coverage) and the header text that says their units and signs, for one
  scanline EXR (written by :func:`caustic_addon.blender.uv_curvature.write_maps`).
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Mapping

import numpy as np

__all__ = [
    "MAPPINGS",
    "curvature_range",
    "normalise",
    "write_png",
    "read_png",
    "read_png_text",
    "exr_channels",
    "describe",
    "EXR_NOTE",
]

MAPPINGS = ("curvature", "convexity", "concavity")
QUANTITIES = ("H", "K", "k1", "k2")


def curvature_range(range_: float | None = None, radius: float | None = None) -> float:
    """The range in 1/m from a curvature (``range_``) or a radius (``radius``, c = 1/r)."""
    if (range_ is None) == (radius is None):
        raise ValueError("give the map's range as a curvature or as a radius, one of them")
    c = float(range_) if range_ is not None else 1.0 / float(radius)
    if not np.isfinite(c) or c <= 0:
        raise ValueError(f"the map's range must be a positive curvature or radius, got {range_ or radius!r}")
    return c


def normalise(values: np.ndarray, c: float, mapping: str = "curvature", filled=None) -> np.ndarray:
    """``values`` (any curvature, 1/m; K in 1/m^2 with c in 1/m^2) mapped to 0..1 (see the module)."""
    if mapping not in MAPPINGS:
        raise ValueError(f"unknown map {mapping!r}: use one of {MAPPINGS}")
    x = np.asarray(values, dtype=np.float64) / float(c)
    if mapping == "curvature":
        out = 0.5 + 0.5 * np.clip(x, -1.0, 1.0)
        empty = 0.5
    elif mapping == "convexity":
        out, empty = np.clip(x, 0.0, 1.0), 0.0
    else:
        out, empty = np.clip(-x, 0.0, 1.0), 0.0
    out = np.where(np.isfinite(out), out, empty)
    if filled is not None:
        out = np.where(filled, out, empty)
    return out


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


def _check_path(path) -> str:
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise OSError(f"Cannot write '{path}': the folder '{folder}' does not exist.")
    if not os.access(folder, os.W_OK):
        raise OSError(f"Cannot write '{path}': the folder '{folder}' is not writable.")
    return path


def write_png(path, image01: np.ndarray, bits: int = 16, text: Mapping[str, object] | None = None) -> str:
    """A grey PNG of ``image01`` (h, w) in 0..1, row 0 at v = 0 (flipped: the file's first row is
    v = 1), ``bits`` 8 or 16, with ``text`` as tEXt chunks (Latin-1 keys up to 79 bytes)."""
    if bits not in (8, 16):
        raise ValueError(f"PNG maps are 8 or 16 bit, not {bits}")
    a = np.asarray(image01, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"a grey map is (height, width), got {a.shape}")
    path = _check_path(path)
    top = np.clip(a[::-1], 0.0, 1.0)
    if bits == 8:
        px = np.round(top * 255.0).astype(">u1")
    else:
        px = np.round(top * 65535.0).astype(">u2")
    h, w = px.shape
    raw = np.empty((h, 1 + px.dtype.itemsize * w), np.uint8)
    raw[:, 0] = 0  # filter type None per row
    raw[:, 1:] = px.view(np.uint8).reshape(h, -1)
    out = [b"\x89PNG\r\n\x1a\n", _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bits, 0, 0, 0, 0))]
    for key, value in (text or {}).items():
        k = str(key).encode("latin-1")[:79]
        out.append(_chunk(b"tEXt", k + b"\x00" + str(value).encode("latin-1", errors="replace")))
    out.append(_chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)))
    out.append(_chunk(b"IEND", b""))
    tmp = path + ".partial"
    with open(tmp, "wb") as fh:
        fh.write(b"".join(out))
    os.replace(tmp, path)
    return path


def _chunks(data: bytes):
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG file")
    i = 8
    while i < len(data):
        (n,) = struct.unpack(">I", data[i : i + 4])
        yield data[i + 4 : i + 8], data[i + 8 : i + 8 + n]
        i += 12 + n


def read_png_text(path) -> dict[str, str]:
    """The tEXt chunks of a PNG as a dict."""
    with open(path, "rb") as fh:
        data = fh.read()
    out = {}
    for kind, body in _chunks(data):
        if kind == b"tEXt":
            k, _, v = body.partition(b"\x00")
            out[k.decode("latin-1")] = v.decode("latin-1")
    return out


def read_png(path) -> np.ndarray:
    """A grey PNG written by :func:`write_png` (filter 0, 8/16 bit) as 0..1, row 0 at v = 0."""
    with open(path, "rb") as fh:
        data = fh.read()
    idat = b""
    for kind, body in _chunks(data):
        if kind == b"IHDR":
            w, h, bits = struct.unpack(">IIB", body[:9])
        elif kind == b"IDAT":
            idat += body
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, -1)
    if (raw[:, 0] != 0).any():
        raise ValueError("only unfiltered rows are read back")
    dt = ">u1" if bits == 8 else ">u2"
    px = raw[:, 1:].copy().view(dt).reshape(h, w).astype(np.float64)
    return (px / (255.0 if bits == 8 else 65535.0))[::-1]


def exr_channels(result, outputs=None) -> dict[str, np.ndarray]:
    """The float channels of a UV bake result (H, K, k1, k2, d1.xyz, d2.xyz, A), empty texels 0;
    only those in ``outputs`` (and A) when given."""
    filled = np.asarray(result.filled)
    out = {}
    for name in QUANTITIES:
        value = getattr(result, name, None)
        if value is not None and (outputs is None or name in outputs):
            out[name] = np.where(filled, value, 0.0).astype(np.float32)
    for name in ("d1", "d2"):
        value = getattr(result, name, None)
        if value is not None and (outputs is None or name in outputs):
            for i, axis in enumerate("xyz"):
                out[f"{name}.{axis}"] = np.where(filled, value[..., i], 0.0).astype(np.float32)
    out["A"] = np.asarray(result.coverage, dtype=np.float32)
    return out


EXR_NOTE = (
    "curvature of the surface: H = (k1 + k2)/2 [1/m], K = k1 k2 [1/m^2], k1 >= k2 [1/m], positive "
    "where the surface bends away from its normal (convex); d1, d2: unit world-space directions of "
    "k1, k2 (a line field: the sign is arbitrary); A: 1 where the texel has its own value"
)


def describe(mapping: str, quantity: str, c: float) -> str:
    unit = "1/m^2" if quantity == "K" else "1/m"
    radius = "" if quantity == "K" else f" (a sphere of radius {1e3 / c:.4g} mm)"
    if mapping == "curvature":
        return f"{quantity}: 0.5 flat, 1 at +{c:.4g} {unit}{radius} or more convex, 0 as concave"
    if mapping == "convexity":
        return f"{quantity}: 0 flat or concave, 1 at +{c:.4g} {unit}{radius} or more convex"
    return f"{quantity}: 0 flat or convex, 1 at -{c:.4g} {unit}{radius} or more concave"
