"""The small interface every GPU pass is written against, and the choice of host.

A pass describes its shaders with :class:`ShaderSpec` (declarations as data, bodies as GLSL
without ``#version`` or declarations) and then only creates float32 RGBA textures, framebuffers
with several such targets, meshes of vertex attributes, draws triangles and reads back. A host
turns a spec into its own kind of program: moderngl prepends ``#version 330`` declarations,
Blender's ``gpu`` module builds a ``GPUShaderCreateInfo`` (uniforms in one uniform block).

Conventions shared by both hosts:

* images are numpy float32 arrays of shape (height, width, 4); row 0 is y = 0 of the texture
  (the bottom in GL's window convention: ``gl_FragCoord.y`` = row + 0.5);
* ``fragment_out[i]`` writes colour target ``i`` of the framebuffer;
* no face culling unless a draw asks for ``cull='back'`` or ``'front'`` (front faces are the ones
  counter-clockwise in window coordinates, GL's default); no scissor unless a clear asks for a
  ``rect``; blending is off unless a draw asks for ``blend='additive'`` (``dst = src + dst`` for
  all four channels, in float32);
* uniform types: float, int, vec2, ivec2, vec4, ivec4, mat4 (no vec3: pad to vec4); a mat4 is
  given as a numpy (4, 4) matrix M acting on column vectors (``M @ p``), as in mathutils;
* samplers are float 2D textures read with ``texelFetch`` (nearest, no mipmaps).

Nothing here imports ``gpu`` or ``moderngl``; the hosts do so when they are created.
"""

from __future__ import annotations

import os
import sys
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "GPUUnavailable",
    "ShaderSpec",
    "Host",
    "glsl_library",
    "get_host",
    "UNIFORM_TYPES",
]

GLSL_DIR = Path(__file__).resolve().parent / "glsl"

#: Uniform types a spec may declare, with their size in float32 words.
UNIFORM_TYPES = {"float": 1, "int": 1, "vec2": 2, "ivec2": 2, "vec4": 4, "ivec4": 4, "mat4": 16}
ATTRIBUTE_TYPES = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}
VARYING_TYPES = ("float", "vec2", "vec3", "vec4", "int", "ivec2")
INTERPOLATIONS = ("smooth", "flat", "noperspective")


class GPUUnavailable(RuntimeError):
    """No GPU host can draw here (no Blender GPU context and no usable moderngl/EGL)."""


def glsl_library(name: str) -> str:
    """Source of ``glsl/<name>.glsl`` (a library of plain functions)."""
    return (GLSL_DIR / f"{name}.glsl").read_text(encoding="utf-8")


@dataclass(frozen=True)
class ShaderSpec:
    """A program described once for every host.

    ``vertex_source`` and ``fragment_source`` hold functions and ``main`` only; every name they
    use from outside is declared here. ``libraries`` are GLSL files of ``glsl/`` prepended to both
    stages (after the declarations).
    """

    name: str
    vertex_source: str
    fragment_source: str
    vertex_in: tuple[tuple[str, str], ...] = ()  # (type, name)
    varyings: tuple[tuple[str, str, str], ...] = ()  # (interpolation, type, name)
    fragment_out: tuple[str, ...] = ("out_color",)  # vec4 targets, in slot order
    uniforms: tuple[tuple[str, str], ...] = ()  # (type, name)
    samplers: tuple[str, ...] = ()
    libraries: tuple[str, ...] = ("rayspace",)
    defines: tuple[tuple[str, str], ...] = ()  # (name, value), emitted as #define

    def __post_init__(self):
        for t, n in self.uniforms:
            if t not in UNIFORM_TYPES:
                raise ValueError(f"{self.name}: uniform {n!r} has unsupported type {t!r}")
        for t, n in self.vertex_in:
            if t not in ATTRIBUTE_TYPES:
                raise ValueError(f"{self.name}: attribute {n!r} has unsupported type {t!r}")
        for i, t, n in self.varyings:
            if i not in INTERPOLATIONS or t not in VARYING_TYPES:
                raise ValueError(f"{self.name}: varying {n!r} has unsupported {i!r} {t!r}")
            if t.startswith(("int", "ivec")) and i != "flat":
                raise ValueError(f"{self.name}: integer varying {n!r} must be flat")
        if not 1 <= len(self.fragment_out) <= 8:
            raise ValueError(f"{self.name}: 1 to 8 fragment outputs")

    def library_source(self) -> str:
        defs = "".join(f"#define {k} {v}\n" for k, v in self.defines)
        return defs + "".join(glsl_library(n) + "\n" for n in self.libraries)


class Texture:
    """A host's float32 RGBA 2D texture; ``native`` is the host object."""

    def __init__(self, native, width: int, height: int):
        self.native = native
        self.width = int(width)
        self.height = int(height)

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height


class Framebuffer:
    """Colour targets (float32 RGBA textures, all the same size) and an optional depth buffer."""

    def __init__(self, native, targets: Sequence[Texture], depth):
        self.native = native
        self.targets = tuple(targets)
        self.depth = depth
        self.width, self.height = self.targets[0].size


class Program:
    def __init__(self, native, spec: ShaderSpec):
        self.native = native
        self.spec = spec


class Mesh:
    """Vertex attributes (and optional triangle indices) ready to draw with a program."""

    def __init__(self, native, count: int):
        self.native = native
        self.count = int(count)


def as_image(data, width: int, height: int) -> np.ndarray:
    """``data`` as a C-contiguous float32 (height, width, 4) array (fewer channels padded)."""
    a = np.asarray(data, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.shape[:2] != (height, width) or a.ndim != 3 or not 1 <= a.shape[2] <= 4:
        raise ValueError(f"texture data of shape {a.shape} for a {width}x{height} RGBA texture")
    if a.shape[2] < 4:
        a = np.concatenate([a, np.zeros((height, width, 4 - a.shape[2]), np.float32)], axis=2)
    return np.ascontiguousarray(a)


def check_uniforms(program: Program, uniforms: Mapping) -> dict[str, np.ndarray]:
    """Uniform values as float32/int32 arrays in GL's memory order (mat4 column-major)."""
    declared = dict((n, t) for t, n in program.spec.uniforms)
    missing = set(declared) - set(uniforms)
    extra = set(uniforms) - set(declared)
    if missing or extra:
        raise ValueError(
            f"{program.spec.name}: uniforms missing {sorted(missing)}, undeclared {sorted(extra)}"
        )
    out = {}
    for n, t in declared.items():
        dt = np.int32 if t.startswith(("int", "ivec")) else np.float32
        v = np.asarray(uniforms[n], dtype=dt)
        if t == "mat4":
            v = v.reshape(4, 4).T  # column-major
        v = np.ascontiguousarray(v).reshape(-1)
        if v.size != UNIFORM_TYPES[t]:
            raise ValueError(f"{program.spec.name}: uniform {n!r} ({t}) got {v.size} values")
        out[n] = v
    return out


def check_textures(program: Program, textures: Mapping | None) -> dict:
    """``textures`` as a dict that names exactly the program's samplers."""
    textures = dict(textures or {})
    if set(textures) != set(program.spec.samplers):
        raise ValueError(
            f"{program.spec.name}: textures {sorted(textures)} for samplers {program.spec.samplers}"
        )
    return textures


class Host(ABC):
    """What a pass may ask of a GPU. Both hosts produce the same float32 results."""

    name: str = "abstract"

    @abstractmethod
    def texture(self, width: int, height: int, data=None) -> Texture:
        """A float32 RGBA texture, zero or filled from ``data`` (height, width, <=4)."""

    @abstractmethod
    def read_texture(self, texture: Texture) -> np.ndarray:
        """Contents of a texture as float32 (height, width, 4)."""

    def texture_uncleared(self, width: int, height: int) -> Texture:
        """A float32 RGBA texture whose texels are undefined until drawn: for targets a pass
        writes wherever it later reads (at 4096^2 a clear costs as much as a full-screen pass,
        mostly the first touch of new memory). Hosts that can skip the clear override this."""
        return self.texture(width, height)

    def read_texture_owned(self, texture: Texture) -> np.ndarray:
        """Like :meth:`read_texture`, but the array may wrap the host's own read-back memory
        (writable, not shared with anything else): one fresh buffer instead of two. Hosts that
        can read without the extra copy override this."""
        return self.read_texture(texture)

    @abstractmethod
    def framebuffer(self, targets: Sequence[Texture], depth: bool = False) -> Framebuffer:
        """A framebuffer writing ``targets`` in order (1 to 8), with a float depth buffer if asked."""

    @abstractmethod
    def clear(self, framebuffer: Framebuffer, color=(0.0, 0.0, 0.0, 0.0), depth: float = 1.0, rect=None):
        """Set every colour target to ``color`` (and the depth buffer to ``depth``); only inside
        ``rect`` = (x, y, width, height) in pixels when given."""

    @abstractmethod
    def program(self, spec: ShaderSpec) -> Program:
        """Compile a spec; raises RuntimeError with the compiler's message on failure."""

    @abstractmethod
    def mesh(self, program: Program, attributes: Mapping[str, np.ndarray], indices=None) -> Mesh:
        """Vertex buffers for ``program``'s ``vertex_in`` (each (n, k) float32) and optional
        triangle indices ((m, 3) integers); without indices every three vertices are a triangle."""

    @abstractmethod
    def draw(
        self,
        framebuffer: Framebuffer,
        program: Program,
        mesh: Mesh,
        uniforms: Mapping | None = None,
        textures: Mapping[str, Texture] | None = None,
        blend: str = "none",
        depth_test: bool = False,
        cull: str = "none",
    ):
        """Draw ``mesh``'s triangles into the whole framebuffer. ``blend``: 'none' or 'additive'.
        ``depth_test``: keep the nearest fragment (less-or-equal) and write depth. ``cull``:
        'none', 'back' (drop triangles clockwise in window coordinates) or 'front'."""

    @abstractmethod
    def read(self, framebuffer: Framebuffer, slot: int = 0) -> np.ndarray:
        """Colour target ``slot`` as float32 (height, width, 4)."""

    @abstractmethod
    def release(self, *objects):
        """Free textures, framebuffers, programs and meshes now (the host may keep none)."""

    @abstractmethod
    def close(self):
        """Release everything this host made; the host is unusable afterwards."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # helpers shared by passes -------------------------------------------------------------
    def shared_program(self, spec: ShaderSpec) -> Program:
        """``program(spec)`` compiled once per host and kept until the host closes (passes made
        again for every bake do not compile again); never ``release`` what this returns."""
        cache = self.__dict__.setdefault("_shared_programs", {})
        key = (spec, spec.library_source())  # a library edited in between compiles again
        if key not in cache:
            cache[key] = self.program(spec)
        return cache[key]

    def fullscreen_mesh(self, program: Program) -> Mesh:
        """One triangle covering clip space [-1, 1]^2, attribute ``pos`` (vec2)."""
        pos = np.array([[-1.0, -1.0], [3.0, -1.0], [-1.0, 3.0]], dtype=np.float32)
        return self.mesh(program, {"pos": pos})


CULL_MODES = ("none", "back", "front")


def check_draw_modes(blend: str, cull: str):
    if blend not in ("none", "additive"):
        raise ValueError(f"blend must be 'none' or 'additive', not {blend!r}")
    if cull not in CULL_MODES:
        raise ValueError(f"cull must be one of {CULL_MODES}, not {cull!r}")


def check_rect(framebuffer: Framebuffer, rect) -> tuple[int, int, int, int] | None:
    """``rect`` as four ints (x, y, width, height), or None for the whole framebuffer."""
    if rect is None:
        return None
    x, y, w, h = (int(v) for v in rect)
    if w < 0 or h < 0:
        raise ValueError(f"rect {rect!r} has a negative size")
    return x, y, w, h


def in_blender() -> bool:
    """True inside Blender or once ``bpy`` is imported; never imports ``bpy`` or ``gpu`` itself."""
    return "bpy" in sys.modules


def get_host(backend: str = "auto", warm_up: bool = True) -> Host:
    """A host to run passes on.

    ``backend``: ``'blender'`` (Blender's gpu module), ``'moderngl'`` (standalone EGL context) or
    ``'auto'``: Blender's gpu when running inside Blender or under ``bpy`` and it can draw, else
    moderngl. Under ``bpy`` in background mode Blender's gpu refuses to draw until it has made a
    GPU context; ``auto`` and ``'blender'`` do the tiny Workbench warm-up render that makes it
    (about 0.3 s, once per process) unless ``warm_up`` is False, because otherwise a background
    bake would silently fall back to a second GL stack. The environment variable
    ``CAUSTIC_GPU_BACKEND`` overrides ``'auto'``. Raises :class:`GPUUnavailable` when nothing can
    draw.
    """
    if backend == "auto":
        backend = os.environ.get("CAUSTIC_GPU_BACKEND", "auto") or "auto"
    if backend not in ("auto", "blender", "moderngl"):
        raise ValueError(f"unknown GPU backend {backend!r}: use 'auto', 'blender' or 'moderngl'")
    reasons = []
    if backend in ("auto", "blender"):
        if in_blender():
            from .hosts.blender_host import BlenderHost

            try:
                return BlenderHost(warm_up=warm_up)
            except GPUUnavailable as e:
                if backend == "blender":
                    raise
                reasons.append(str(e))
        elif backend == "blender":
            raise GPUUnavailable("Blender's gpu module is not importable here (not inside Blender or bpy).")
    from .hosts.moderngl_host import ModernGLHost

    try:
        return ModernGLHost()
    except GPUUnavailable as e:
        reasons.append(str(e))
    raise GPUUnavailable("No GPU context could be made: " + " ".join(reasons))
