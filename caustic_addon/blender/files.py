"""Opening and saving .blend files for the command line and the demo (one place, one wording).

Errors are :class:`FileError` with one sentence and an exit status (1: bad input, 2: bad usage).
"""

from __future__ import annotations

import os

BLEND_MAGIC = (b"BLENDER", b"\x1f\x8b", b"\x28\xb5\x2f\xfd")  # plain, gzip, zstd


class FileError(Exception):
    """A one-line message for stderr; the command exits with ``code``."""

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


def check_blend_file(path: str) -> None:
    if not os.path.exists(path):
        raise FileError(f"Cannot read '{path}': no such file.")
    if os.path.isdir(path):
        raise FileError(f"Cannot read '{path}': it is a folder, not a .blend file.")
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        raise FileError(f"Cannot read '{path}': {exc.strerror}.") from exc
    if not head.startswith(BLEND_MAGIC):
        raise FileError(f"Cannot read '{path}': it is not a .blend file.")


def open_scene(path: str | None, sample: str = "curvature"):
    """Open ``path``, or the bundled sample (the repository's file, else built in memory)."""
    import bpy

    from . import samples

    if path is None:
        if sample == "caustics":
            path, build = samples.repo_sample_file(samples.CAUSTICS_FILE), samples.build_caustics_scene
        else:
            path, build = samples.repo_sample_path(), samples.build_curvature_scene
        if path is None:
            bpy.ops.wm.read_factory_settings(use_empty=True)
            build(bpy.context.scene)
            return "bundled sample (built in memory)"
    check_blend_file(path)
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "unknown error"
        first = first.removeprefix("Error: ")
        raise FileError(f"Cannot read '{path}': {first}") from exc
    return path


def save(path: str) -> None:
    import bpy

    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise FileError(f"Cannot save '{path}': {exc.strerror}.") from exc
    if not os.access(folder, os.W_OK):
        raise FileError(f"Cannot save '{path}': the folder is not writable.")
    try:
        bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(path), compress=True, copy=True)
    except RuntimeError as exc:
        raise FileError(f"Cannot save '{path}': {str(exc).strip().splitlines()[0]}") from exc


def ensure_registered() -> None:
    """Register the add-on unless it is: its properties (``scene.caustic``: a bake's roles and
    settings) must exist before a scene's are read."""
    import bpy

    from .. import register

    if not hasattr(bpy.types.Scene, "caustic"):
        register()
