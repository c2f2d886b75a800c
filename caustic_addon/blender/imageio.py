"""Float images out of the add-on: OpenEXR files, PNG previews and Blender images.

Row conventions, all in one place:

- The bakes return arrays with **row 0 at v = 0** (the bottom of the UV square).
- An EXR file stores **row 0 at the top** (v = 1), as every image viewer and compositor expects,
  so :func:`write_exr` flips the rows and :func:`read_exr` flips them back: a round trip is the
  identity on the bake's arrays.
- Blender's ``Image.pixels`` start at the **bottom** row (v = 0), like the bakes: no flip there.

Only :func:`to_blender_image` touches ``bpy``; the rest needs numpy and the ``OpenEXR`` package
(imported when a file is written or read) or matplotlib (PNG previews).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = [
    "ImageIOError",
    "write_exr",
    "read_exr",
    "exr_channel_names",
    "tone_map",
    "write_png",
    "to_blender_image",
    "blender_image_pixels",
]


class ImageIOError(OSError):
    """An image could not be written or read; the message is one sentence."""


def _channels_from(image, channels) -> dict[str, np.ndarray]:
    """``{name: (h, w) float32}`` from a mapping, or from an (h, w[, c]) array and c names."""
    if isinstance(image, Mapping):
        out = {str(k): np.asarray(v, dtype=np.float32) for k, v in image.items()}
    else:
        a = np.asarray(image, dtype=np.float32)
        if a.ndim == 2:
            a = a[:, :, None]
        if a.ndim != 3:
            raise ImageIOError(
                f"An image must be (height, width) or (height, width, channels), got {a.shape}."
            )
        if channels is None:
            channels = {1: ("Y",), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}.get(a.shape[2])
            if channels is None:
                raise ImageIOError(f"Name the {a.shape[2]} channels of the image (channels=...).")
        channels = list(channels)
        if len(channels) != a.shape[2]:
            raise ImageIOError(
                f"{len(channels)} channel names given for an image with {a.shape[2]} channels."
            )
        out = {str(name): a[:, :, k] for k, name in enumerate(channels)}
    if not out:
        raise ImageIOError("An image needs at least one channel.")
    shapes = {v.shape for v in out.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2 or 0 in next(iter(shapes)):
        raise ImageIOError(f"All channels must be non-empty 2-D arrays of one size, got {sorted(shapes)}.")
    if len(set(out)) != len(out) or any(not name for name in out):
        raise ImageIOError("Channel names must be unique and non-empty.")
    return out


def _check_writable(path: str) -> str:
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise ImageIOError(f"Cannot write '{path}': it is a folder.")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise ImageIOError(f"Cannot write '{path}': {exc.strerror}.") from exc
    if not os.access(folder, os.W_OK):
        raise ImageIOError(f"Cannot write '{path}': the folder is not writable.")
    return path


def write_exr(
    path,
    image,
    channels: Sequence[str] | None = None,
    *,
    compression: str = "ZIP",
    attributes: Mapping[str, object] | None = None,
) -> str:
    """Write a float32 scanline EXR; ``image`` has row 0 at v = 0 (it is flipped into the file).

    ``image`` is an (h, w, c) array whose channels are named by ``channels`` (default R, G, B for
    three channels: a caustic image; pass ``("H", "K", "A")`` for a curvature texture), or a
    mapping from channel name to an (h, w) array. ``attributes`` go into the header as extra
    string/float attributes (e.g. units). Returns the path.
    """
    import OpenEXR

    path = _check_writable(path)
    planes = _channels_from(image, channels)
    modes = {
        "NONE": OpenEXR.NO_COMPRESSION,
        "ZIP": OpenEXR.ZIP_COMPRESSION,
        "PIZ": OpenEXR.PIZ_COMPRESSION,
        "RLE": OpenEXR.RLE_COMPRESSION,
    }
    if compression not in modes:
        raise ImageIOError(f"Unknown EXR compression {compression!r}; use one of {', '.join(modes)}.")
    header = {"compression": modes[compression], "type": OpenEXR.scanlineimage}
    for key, value in (attributes or {}).items():
        header[str(key)] = value if isinstance(value, (int, float)) else str(value)
    # The file's first scanline is the top of the picture (v = 1): flip the bake's rows.
    data = {name: np.ascontiguousarray(plane[::-1]) for name, plane in planes.items()}
    try:
        with OpenEXR.File(header, data) as exr:
            exr.write(path)
    except (OSError, RuntimeError) as exc:
        raise ImageIOError(f"Cannot write '{path}': {exc}.") from exc
    return path


def read_exr(path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR as ``{name: (h, w) float32}`` with row 0 at v = 0.

    Channels keep their own names (R, G and B stay separate). The inverse of :func:`write_exr`.
    """
    import OpenEXR

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ImageIOError(f"Cannot read '{path}': no such file.")
    try:
        with OpenEXR.File(path, separate_channels=True) as exr:
            chans = exr.channels()
            return {
                name: np.ascontiguousarray(ch.pixels[::-1], dtype=np.float32) for name, ch in chans.items()
            }
    except (OSError, RuntimeError) as exc:
        raise ImageIOError(f"Cannot read '{path}': it is not a readable EXR file.") from exc


def exr_channel_names(path) -> list[str]:
    """The channel names stored in an EXR file (sorted, as the file lists them)."""
    return list(read_exr(path))


def stack(channels: Mapping[str, np.ndarray], names: Sequence[str]) -> np.ndarray:
    """``(h, w, len(names))`` from the named planes of :func:`read_exr`."""
    missing = [n for n in names if n not in channels]
    if missing:
        raise ImageIOError(f"The image has no channel {missing[0]!r} (it has {', '.join(sorted(channels))}).")
    return np.stack([channels[n] for n in names], axis=-1)


# --- previews ---------------------------------------------------------------------------------------


def tone_map(image: np.ndarray, white: float | None = None, percentile: float = 99.5) -> np.ndarray:
    """Irradiance (h, w, 3) to display values in [0, 1] (sRGB-ish gamma), row order kept.

    ``white`` is the irradiance shown as full white; by default the ``percentile`` of the lit
    texels, so that a bright caustic does not turn everything else black. Returns float in [0, 1].
    """
    a = np.asarray(image, dtype=np.float64)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    a = np.nan_to_num(np.clip(a[:, :, :3], 0.0, None), nan=0.0, posinf=0.0)
    if white is None:
        peak = a.max(axis=2)
        lit = peak[peak > 0]
        white = float(np.percentile(lit, percentile)) if lit.size else 1.0
    white = white if white > 0 else 1.0
    x = a / white
    mapped = x / (1.0 + x) * 2.0  # Reinhard, scaled so that x = 1 maps to 1
    return np.clip(mapped, 0.0, 1.0) ** (1.0 / 2.2)


def write_png(path, image: np.ndarray, white: float | None = None) -> str:
    """A tone-mapped 8-bit preview; ``image`` has row 0 at v = 0, so v = 1 is the top of the PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = _check_writable(path)
    rgb = tone_map(image, white)
    try:
        plt.imsave(path, rgb[::-1], format="png")
    except OSError as exc:
        raise ImageIOError(f"Cannot write '{path}': {exc.strerror or exc}.") from exc
    return path


# --- Blender images -----------------------------------------------------------------------------------


def to_blender_image(name: str, image: np.ndarray, *, pack: bool = True):
    """Store ``image`` (h, w, 3|4, row 0 = v = 0) in the float, non-colour image ``name``.

    An existing image of that name is reused (resized if needed) so that materials and editors that
    show it keep showing it after a re-bake; a byte image of that name is turned into a float one.
    With ``pack`` the pixels are packed into the .blend so that they survive saving. Returns the
    ``bpy.types.Image``.
    """
    import bpy

    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    h, w, c = a.shape
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[:, :, : min(c, 3)] = a[:, :, : min(c, 3)]
    if c == 1:
        rgba[:, :, 1] = rgba[:, :, 2] = a[:, :, 0]
    elif c >= 4:
        rgba[:, :, 3] = a[:, :, 3]
    img = bpy.data.images.get(name)
    if img is not None and not img.is_float:
        # A byte image cannot hold irradiance: replace it, keeping whatever pointed at it.
        fresh = bpy.data.images.new(name + ".float", w, h, alpha=False, float_buffer=True, is_data=True)
        img.user_remap(fresh)
        bpy.data.images.remove(img)
        fresh.name = name
        img = fresh
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=False, float_buffer=True, is_data=True)
    # Set these before resizing: changing the colour space reloads a packed image's buffer.
    if img.colorspace_settings.name != "Non-Color":
        img.colorspace_settings.name = "Non-Color"
    if img.alpha_mode != "NONE":
        img.alpha_mode = "NONE"
    if tuple(img.size) != (w, h):
        img.scale(w, h)
    # Until the material wiring holds it (the UI issue), keep the image through save and reload.
    img.use_fake_user = True
    img.pixels.foreach_set(rgba.ravel())
    img.update()
    if pack:
        img.pack()
    return img


def blender_image_pixels(img) -> np.ndarray:
    """An image's pixels as (h, w, 4) float32 with row 0 = the bottom (v = 0)."""
    w, h = img.size
    out = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(out)
    return out.reshape(h, w, 4)
