"""Per-item GPU evaluation: N items in, each a few vec4s, through one fragment shader, N out.

The tests use it to run every GLSL library function on the same vectors as the numpy core; a
pass may use it for per-element work on arrays that are not images.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .host import Host, ShaderSpec

FULLSCREEN_VS = "void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n"


def map_spec(
    name: str,
    body: str,
    n_in: int,
    n_out: int,
    functions: str = "",
    libraries=("rayspace",),
    samplers: tuple = (),
    defines: tuple = (),
    uniforms: tuple = (),
) -> ShaderSpec:
    """Spec whose fragment reads ``in0..`` (vec4) at its texel and runs ``body`` that sets ``out0..``.

    ``samplers``, ``defines`` and ``uniforms`` are declared too (textures a library reads, such as
    the glass's BVH); :func:`map_texels` binds them from its ``textures`` and ``uniforms``."""
    fetch = "".join(f"  vec4 in{i} = texelFetch(tex_in{i}, p, 0);\n" for i in range(n_in))
    zero = "".join(f"  out{k} = vec4(0.0);\n" for k in range(n_out))
    fs = f"{functions}\nvoid main()\n{{\n  ivec2 p = ivec2(gl_FragCoord.xy);\n{fetch}{zero}{body}\n}}\n"
    return ShaderSpec(
        name=name,
        vertex_source=FULLSCREEN_VS,
        fragment_source=fs,
        vertex_in=(("vec2", "pos"),),
        fragment_out=tuple(f"out{k}" for k in range(n_out)),
        samplers=tuple(f"tex_in{i}" for i in range(n_in)) + tuple(samplers),
        libraries=tuple(libraries),
        defines=tuple(defines),
        uniforms=tuple(uniforms),
    )


def map_texels(
    host: Host,
    spec: ShaderSpec,
    inputs: Sequence[np.ndarray],
    width: int = 256,
    textures: dict | None = None,
    uniforms: dict | None = None,
) -> list[np.ndarray]:
    """Run a :func:`map_spec` program on inputs of shape (N, <=4); returns its outputs, (N, 4) each.

    ``textures``: the spec's extra samplers, name -> float32 (h, w, 4) array or host texture."""
    arrays = [np.asarray(a, dtype=np.float32).reshape(len(a), -1) for a in inputs]
    n = len(arrays[0])
    w = max(1, min(width, n))
    h = -(-n // w)
    made = []
    try:
        texs = []
        for a in arrays:
            img = np.zeros((h * w, 4), np.float32)
            img[:n, : a.shape[1]] = a
            texs.append(host.texture(w, h, img.reshape(h, w, 4)))
        made += texs
        bound = {f"tex_in{i}": t for i, t in enumerate(texs)}
        for name, t in (textures or {}).items():
            if isinstance(t, np.ndarray):
                t = host.texture(t.shape[1], t.shape[0], t)
                made.append(t)
            bound[name] = t
        targets = [host.texture(w, h) for _ in spec.fragment_out]
        made += targets
        fb = host.framebuffer(targets)
        prog = host.program(spec)
        mesh = host.fullscreen_mesh(prog)
        made += [fb, prog, mesh]
        host.draw(fb, prog, mesh, uniforms=uniforms or {}, textures=bound)
        return [host.read(fb, k).reshape(-1, 4)[:n] for k in range(len(targets))]
    finally:
        host.release(*reversed(made))
