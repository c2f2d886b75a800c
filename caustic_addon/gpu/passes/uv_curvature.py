"""UV-space curvature bakes (DESIGN.md section 4): curvature per texel of a UV layout.

Two bakes, one margin:

* **Own UVs** (:func:`bake_uv_curvature`). The per-vertex curvature of the mesh
  (:func:`caustic_addon.core.curvature.vertex_curvature`, at the chosen radius, with principal
  curvatures and directions when asked) is rasterised into the mesh's UV layout as vertex
  attributes (gl_Position from UV), so each texel gets the linear interpolation of its
  triangle's corner values: second order inside triangles, and continuous across UV seams since
  the values belong to the welded 3D vertices. ``method="texel"`` keeps the earlier estimate
  (position and normal per texel, the four normal-ray triplets of the neighbouring texels,
  ``rs_triplet_coefficients_from_rays``), which is first order inside a triangle (the
  interpolated normals have one constant derivative per triangle); the benchmark compares both.
* **Selected to active** (:func:`bake_selected_to_active`). The target (low-poly) mesh is
  rasterised into its UV layout with its position and normal per texel; each texel casts a ray
  as Blender's *Selected to Active* bake does (from the surface pushed out by ``extrusion`` along
  the normal, inward, up to ``max_ray_distance``; or from the matching point of a ``cage`` mesh
  towards the target's point) against the source (high-poly) mesh, whose triangles sit in an
  implicit BVH in float textures (:mod:`caustic_addon.core.bvh`), traversed in the fragment
  shader; the nearest hit's barycentrics interpolate the source's per-vertex curvature.

Margin: a jump flood (Rong and Tan 2006) finds, for every texel within ``margin`` texels of a
baked one, the nearest baked texel (Euclidean, in texels; JFA+1, whose rare misses pick a seed
a fraction of a texel farther), in floor(log2(margin)) + 2 passes instead of one pass per pixel
of margin; the bake writes the seeds alongside its values and the last pass copies the values.
The own-UV bake floods only the tiles near the UV islands' border edges (:func:`margin_band`),
with the same result texel for texel; without directions it carries the values along the flood
(:func:`_carried_bake`, two textures).

Layout of the float targets (RGBA32F): target 0 = (H, K, k1, flag) and, when directions are
asked, target 1 = (d1, 0) and target 2 = (d2, 0) (world space, unit, a line field: the sign is
arbitrary but consistent inside a triangle); k2 = 2H - k1 is formed on the CPU. ``flag`` is 1
on a texel with its own value, 0.5 in the margin, 0 elsewhere.

Input is plain numpy (no bpy); output numpy with row 0 at v = 0 (an EXR writer flips it so that
row 0 of the file is the top, v = 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..host import Host, ShaderSpec

SCALARS = ("H", "K", "k1", "k2")
DIRECTIONS = ("d1", "d2")
OUTPUTS = SCALARS + DIRECTIONS
METHODS = ("vertex", "texel")

# ---------------------------------------------------------------------------------------------
# shaders
# ---------------------------------------------------------------------------------------------

RASTER = ShaderSpec(
    name="caustic_uv_raster",
    vertex_source="""
void main()
{
  v_pos = position;
  v_nrm = normal;
  v_foot = footprint;
  gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0);
}
""",
    fragment_source="""
void main()
{
  out_pos = vec4(v_pos, 1.0);
  out_nrm = vec4(normalize(v_nrm), v_foot);
}
""",
    vertex_in=(("vec2", "uv"), ("vec3", "position"), ("vec3", "normal"), ("float", "footprint")),
    varyings=(("smooth", "vec3", "v_pos"), ("smooth", "vec3", "v_nrm"), ("flat", "float", "v_foot")),
    fragment_out=("out_pos", "out_nrm"),
    libraries=(),
)

CURVATURE = ShaderSpec(
    name="caustic_uv_curvature",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
bool fetch(ivec2 q, ivec2 size, vec3 p0, vec3 n0, float f0, out vec3 p, out vec3 n)
{
  if (q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) {
    return false;
  }
  vec4 a = texelFetch(tex_pos, q, 0);
  vec4 b = texelFetch(tex_nrm, q, 0);
  p = a.xyz;
  n = b.xyz;
  if (a.w <= 0.0) {
    return false;
  }
  float reach = max_step * max(f0, b.w);
  vec3 d = p - p0;
  return dot(d, d) <= reach * reach && dot(n, n0) >= min_cos;
}

void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  ivec2 size = textureSize(tex_pos, 0);
  vec4 a = texelFetch(tex_pos, c, 0);
  vec4 b = texelFetch(tex_nrm, c, 0);
  out_curv = vec4(0.0);
  if (a.w <= 0.0) {
    return;
  }
  vec3 p0 = a.xyz, n0 = b.xyz;
  vec3 p[4];
  vec3 n[4];
  bool ok[4];
  ok[0] = fetch(c + ivec2(1, 0), size, p0, n0, b.w, p[0], n[0]);
  ok[1] = fetch(c + ivec2(0, 1), size, p0, n0, b.w, p[1], n[1]);
  ok[2] = fetch(c + ivec2(-1, 0), size, p0, n0, b.w, p[2], n[2]);
  ok[3] = fetch(c + ivec2(0, -1), size, p0, n0, b.w, p[3], n[3]);
  float h = 0.0, k = 0.0, m = 0.0;
  for (int i = 0; i < 4; i++) {
    int j = (i + 1) % 4;
    if (ok[i] && ok[j]) {
      vec3 abc = rs_triplet_coefficients_from_rays(p0, p[i], p[j], n0, n[i], n[j]);
      vec3 hk = rs_curvature_from_coefficients(abc);
      if (hk.z > 0.0) {
        h += hk.x;
        k += hk.y;
        m += 1.0;
      }
    }
  }
  if (m > 0.0) {
    out_curv = vec4(h / m, k / m, m, 1.0);
  }
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_curv",),
    uniforms=(("float", "max_step"), ("float", "min_cos")),
    samplers=("tex_pos", "tex_nrm"),
)


MAX_TARGETS = 6  # colour targets of one framebuffer that every host takes (Blender: 6)


def _values_raster(targets: int, copies: bool = False, first: bool = True) -> ShaderSpec:
    """Per-corner vec4 values interpolated into ``targets`` colour targets (flag 1 in target 0)
    and the texel's own jump-flood seed in one more. With ``copies`` the seed goes into a second
    target too and the values into ``targets`` more (the banded margin's textures, see
    :func:`margin_band`); ``first`` False: only those copies (for a second draw, where one
    framebuffer cannot take them all)."""
    outs = tuple(f"o{i}" for i in range(targets)) + ("o_seed",) if first else ()
    decl = "" if first else "vec4 "  # not outputs of this draw: locals for the copies
    body = "".join(f"  {decl}o{i} = w{i};\n" for i in range(targets))
    body += f"  o0.w = 1.0;\n  {decl}o_seed = vec4(floor(gl_FragCoord.xy), 1.0, 0.0);\n"
    if copies:
        outs += ("o_seed2",) + tuple(f"c{i}" for i in range(targets))
        body += "  o_seed2 = o_seed;\n" + "".join(f"  c{i} = o{i};\n" for i in range(targets))
    return ShaderSpec(
        name=f"caustic_uv_values{targets}{'c' if copies else ''}{'' if first else 'x'}",
        vertex_source="void main()\n{\n"
        + "".join(f"  w{i} = a{i};\n" for i in range(targets))
        + "  gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0);\n}\n",
        fragment_source="void main()\n{\n" + body + "}\n",
        vertex_in=(("vec2", "uv"),) + tuple(("vec4", f"a{i}") for i in range(targets)),
        varyings=tuple(("smooth", "vec4", f"w{i}") for i in range(targets)),
        fragment_out=outs,
        libraries=(),
    )


TARGET_RASTER = ShaderSpec(
    name="caustic_uv_target_rays",
    vertex_source="""
void main()
{
  v_pos = position;
  v_nrm = normal;
  v_cage = cage;
  gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0);
}
""",
    fragment_source="""
void main()
{
  vec3 n = normalize(v_nrm);
  vec3 o, d;
  if (use_cage > 0) {
    o = v_cage;
    d = v_pos - v_cage;
    float len = length(d);
    d = len > 0.0 ? d / len : -n;
  }
  else {
    o = v_pos + n * extrusion;
    d = -n;
  }
  out_origin = vec4(o, 1.0);
  out_dir = vec4(d, ray_length);
}
""",
    vertex_in=(("vec2", "uv"), ("vec3", "position"), ("vec3", "normal"), ("vec3", "cage")),
    varyings=(("smooth", "vec3", "v_pos"), ("smooth", "vec3", "v_nrm"), ("smooth", "vec3", "v_cage")),
    fragment_out=("out_origin", "out_dir"),
    uniforms=(("float", "extrusion"), ("float", "ray_length"), ("int", "use_cage")),
    libraries=(),
)


def _ray_cast(targets: int, directions: bool) -> ShaderSpec:
    """Nearest hit of each texel's ray against the source's BVH; the hit triangle's per-vertex
    values interpolated by the barycentrics into ``targets`` colour targets (flag 1 on a hit)."""
    outs = tuple(f"o{i}" for i in range(targets)) + ("o_seed",)
    clear = "".join(f"  o{i} = vec4(0.0);\n" for i in range(targets)) + "  o_seed = vec4(0.0);\n"
    interp = ""
    for i in range(targets):
        interp += f"  vec4 a{i} = texelFetch(tex_vals, at(i0 * {targets} + {i}), 0);\n"
        interp += f"  vec4 b{i} = texelFetch(tex_vals, at(i1 * {targets} + {i}), 0);\n"
        interp += f"  vec4 c{i} = texelFetch(tex_vals, at(i2 * {targets} + {i}), 0);\n"
        if directions and i > 0:  # a line field: align the corners' signs to the first corner
            interp += f"  if (dot(a{i}.xyz, b{i}.xyz) < 0.0) b{i} = -b{i};\n"
            interp += f"  if (dot(a{i}.xyz, c{i}.xyz) < 0.0) c{i} = -c{i};\n"
        interp += f"  o{i} = (1.0 - hu - hv) * a{i} + hu * b{i} + hv * c{i};\n"
    return ShaderSpec(
        name=f"caustic_uv_ray_cast{targets}{'d' if directions else ''}",
        vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
        fragment_source="""
ivec2 at(int i)
{
  return ivec2(i % data_width, i / data_width);
}

float box_near(int node, vec3 o, vec3 inv, float t_max)
{
  vec3 lo = texelFetch(tex_nodes, at(2 * node), 0).xyz;
  vec3 hi = texelFetch(tex_nodes, at(2 * node + 1), 0).xyz;
  vec3 t0 = (lo - o) * inv;
  vec3 t1 = (hi - o) * inv;
  vec3 tn = min(t0, t1);
  vec3 tf = max(t0, t1);
  float near = max(max(tn.x, tn.y), tn.z);
  float far = min(min(tf.x, tf.y), tf.z);
  return (near <= far && far >= 0.0 && near <= t_max) ? max(near, 0.0) : 1e30;
}

void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
"""
        + clear
        + """
  vec4 ro = texelFetch(tex_origin, c, 0);
  if (ro.w <= 0.0) {
    return;
  }
  vec4 rd = texelFetch(tex_dir, c, 0);
  vec3 o = ro.xyz;
  vec3 d = rd.xyz;
  float best = rd.w;
  vec3 inv = vec3(abs(d.x) > 1e-30 ? 1.0 / d.x : 1e30,
                  abs(d.y) > 1e-30 ? 1.0 / d.y : 1e30,
                  abs(d.z) > 1e-30 ? 1.0 / d.z : 1e30);
  int stack_node[64];
  float stack_near[64];
  int sp = 0;
  float root = box_near(0, o, inv, best);
  if (root < 1e30) {
    stack_node[0] = 0;
    stack_near[0] = root;
    sp = 1;
  }
  int hit = -1;
  float hu = 0.0, hv = 0.0;
  int leaf0 = first_leaf - 1;
  while (sp > 0) {
    sp -= 1;
    int node = stack_node[sp];
    if (stack_near[sp] > best) {
      continue;
    }
    if (node >= leaf0) {
      int base = (node - leaf0) * leaf_size;
      for (int k = 0; k < leaf_size; k++) {
        int slot = base + k;
        vec4 p0 = texelFetch(tex_tris, at(3 * slot), 0);
        if (p0.w < 0.0) {
          break;
        }
        vec3 e1 = texelFetch(tex_tris, at(3 * slot + 1), 0).xyz - p0.xyz;
        vec3 e2 = texelFetch(tex_tris, at(3 * slot + 2), 0).xyz - p0.xyz;
        vec3 pv = cross(d, e2);
        float det = dot(e1, pv);
        if (det == 0.0) {
          continue;
        }
        float id = 1.0 / det;
        vec3 tv = o - p0.xyz;
        float u = dot(tv, pv) * id;
        if (u < 0.0 || u > 1.0) {
          continue;
        }
        vec3 qv = cross(tv, e1);
        float v = dot(d, qv) * id;
        if (v < 0.0 || u + v > 1.0) {
          continue;
        }
        float t = dot(e2, qv) * id;
        if (t >= 0.0 && t <= best && (hit < 0 || t < best)) {
          best = t;
          hit = slot;
          hu = u;
          hv = v;
        }
      }
    }
    else if (sp < 62) {
      int l = 2 * node + 1;
      float nl = box_near(l, o, inv, best);
      float nr = box_near(l + 1, o, inv, best);
      if (nl <= nr) {
        if (nr < 1e30) { stack_node[sp] = l + 1; stack_near[sp] = nr; sp += 1; }
        if (nl < 1e30) { stack_node[sp] = l; stack_near[sp] = nl; sp += 1; }
      }
      else {
        if (nl < 1e30) { stack_node[sp] = l; stack_near[sp] = nl; sp += 1; }
        if (nr < 1e30) { stack_node[sp] = l + 1; stack_near[sp] = nr; sp += 1; }
      }
    }
  }
  if (hit < 0) {
    return;
  }
  int i0 = int(texelFetch(tex_tris, at(3 * hit), 0).w);
  int i1 = int(texelFetch(tex_tris, at(3 * hit + 1), 0).w);
  int i2 = int(texelFetch(tex_tris, at(3 * hit + 2), 0).w);
"""
        + interp
        + "  o0.w = 1.0;\n  o_seed = vec4(floor(gl_FragCoord.xy), 1.0, 0.0);\n}\n",
        vertex_in=(("vec2", "pos"),),
        fragment_out=outs,
        uniforms=(("int", "first_leaf"), ("int", "leaf_size"), ("int", "data_width")),
        samplers=("tex_origin", "tex_dir", "tex_nodes", "tex_tris", "tex_vals"),
        libraries=(),
    )


JFA_INIT = ShaderSpec(
    name="caustic_jfa_init",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  out_seed = texelFetch(tex_src, c, 0).w > 0.0 ? vec4(vec2(c), 1.0, 0.0) : vec4(0.0);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_seed",),
    samplers=("tex_src",),
    libraries=(),
)

_JFA_SEARCH = """
vec4 nearest_seed(ivec2 c)
{
  ivec2 size = textureSize(tex_seed, 0);
  vec4 best = texelFetch(tex_seed, c, 0);
  vec2 here = vec2(c);
  float bd = 1e30;
  if (best.z > 0.0) {
    vec2 e = best.xy - here;
    bd = dot(e, e);
    if (bd == 0.0) {
      return best;
    }
  }
  for (int dy = -1; dy <= 1; dy++) {
    for (int dx = -1; dx <= 1; dx++) {
      ivec2 q = c + ivec2(dx, dy) * step;
      if ((dx == 0 && dy == 0) || q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) {
        continue;
      }
      vec4 s = texelFetch(tex_seed, q, 0);
      if (s.z > 0.0) {
        vec2 e = s.xy - here;
        float d = dot(e, e);
        if (d < bd) {
          bd = d;
          best = s;
        }
      }
    }
  }
  return bd <= reach2 ? best : vec4(0.0);
}
"""

JFA_STEP = ShaderSpec(
    name="caustic_jfa_step",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source=_JFA_SEARCH + "void main() { out_seed = nearest_seed(ivec2(gl_FragCoord.xy)); }\n",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_seed",),
    uniforms=(("int", "step"), ("float", "reach2")),
    samplers=("tex_seed",),
    libraries=(),
)


def _jfa_last(targets: int) -> ShaderSpec:
    """The last jump-flood step, which also copies the seed texel's values (flag 0.5 in the
    margin)."""
    outs = tuple(f"o{i}" for i in range(targets))
    samplers = ("tex_seed",) + tuple(f"tex_v{i}" for i in range(targets))
    body = "".join(f"  o{i} = texelFetch(tex_v{i}, q, 0);\n" for i in range(targets))
    return ShaderSpec(
        name=f"caustic_jfa_last{targets}",
        vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
        fragment_source=_JFA_SEARCH
        + "void main()\n{\n  ivec2 c = ivec2(gl_FragCoord.xy);\n"
        + "  vec4 s = nearest_seed(c);\n"
        + "".join(f"  o{i} = vec4(0.0);\n" for i in range(targets))
        + "  if (s.z <= 0.0) {\n    return;\n  }\n  ivec2 q = ivec2(s.xy);\n"
        + body
        + "  if (q != c) {\n    o0.w = 0.5;\n  }\n}\n",
        vertex_in=(("vec2", "pos"),),
        fragment_out=outs,
        uniforms=(("int", "step"), ("float", "reach2")),
        samplers=samplers,
        libraries=(),
    )


# ---------------------------------------------------------------------------------------------
# results and inputs
# ---------------------------------------------------------------------------------------------


@dataclass
class UVCurvature:
    """Result of a UV bake: (height, width) float32 arrays, row 0 at v = 0.

    ``H`` and ``K`` always; ``k1``, ``k2`` (k1 >= k2) always for the vertex and selected-to-
    active bakes; ``d1``, ``d2`` (height, width, 3) when asked, else None. ``coverage`` is 1
    where the texel has its own value (inside a triangle; for selected to active, whose ray hit
    the source), 0 elsewhere (margin included); ``filled`` is True where the maps hold a value
    (coverage or margin). ``triplets`` (texel method only): triplets averaged per texel.
    ``covered`` (selected to active): texels inside a target triangle, hit or not.
    """

    H: np.ndarray
    K: np.ndarray
    coverage: np.ndarray
    filled: np.ndarray
    triplets: np.ndarray | None = None
    k1: np.ndarray | None = None
    k2: np.ndarray | None = None
    d1: np.ndarray | None = None
    d2: np.ndarray | None = None
    covered: np.ndarray | None = None
    stats: dict = field(default_factory=dict)

    def channel(self, name: str) -> np.ndarray:
        value = getattr(self, name)
        if value is None:
            raise KeyError(f"the bake did not produce {name!r}")
        return value


def corner_arrays(vertices, normals, uv, faces):
    """Per-corner arrays (3m, ...) of a triangle mesh; ``uv`` per vertex (n, 2) or corner (m, 3, 2)."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    v = np.asarray(vertices, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    cuv = corner_uv(uv, faces, len(v))
    return v[faces], nrm[faces], cuv


def corner_uv(uv, faces, n_vertices):
    """``uv`` per vertex (n, 2) or per corner (m, 3, 2) as per-corner (m, 3, 2) float64."""
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim == 3:
        if uv.shape != (len(faces), 3, 2):
            raise ValueError(f"corner UVs of shape {uv.shape} for {len(faces)} faces")
        return uv
    if uv.shape == (n_vertices, 2):
        return uv[faces]
    raise ValueError(f"UVs of shape {uv.shape}: give (n_vertices, 2) or (n_faces, 3, 2)")


def face_footprint(cpos, cuv, width, height):
    """World length of one texel step on each face: the largest singular value of d(world)/d(texel)."""
    e1 = cpos[:, 1] - cpos[:, 0]
    e2 = cpos[:, 2] - cpos[:, 0]
    t1 = (cuv[:, 1] - cuv[:, 0]) * (width, height)
    t2 = (cuv[:, 2] - cuv[:, 0]) * (width, height)
    det = t1[:, 0] * t2[:, 1] - t1[:, 1] * t2[:, 0]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    # J = [e1 e2] @ inv([t1 t2]); columns dP/dx, dP/dy in texels
    jx = (e1 * t2[:, 1:2] - e2 * t1[:, 1:2]) / det[:, None]
    jy = (-e1 * t2[:, 0:1] + e2 * t1[:, 0:1]) / det[:, None]
    a = np.einsum("ij,ij->i", jx, jx)
    b = np.einsum("ij,ij->i", jx, jy)
    c = np.einsum("ij,ij->i", jy, jy)
    smax = np.sqrt(0.5 * (a + c + np.sqrt((a - c) ** 2 + 4 * b * b)))
    return np.where(ok, smax, 0.0)


def _size(size):
    width, height = (size, size) if np.isscalar(size) else (int(size[0]), int(size[1]))
    if width < 2 or height < 2:
        raise ValueError("the bake needs at least 2x2 texels")
    return int(width), int(height)


def _check_outputs(outputs):
    outputs = tuple(outputs)
    bad = [o for o in outputs if o not in OUTPUTS]
    if bad:
        raise ValueError(f"unknown curvature outputs {bad}: choose from {OUTPUTS}")
    return outputs


def weld(vertices):
    """Vertices at exactly the same position merged: ``(unique, inverse)`` with
    ``unique[inverse] == vertices`` (meshes split along UV seams get one curvature per point)."""
    v = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64))
    rows = v.view(np.dtype((np.void, 24))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    return v[first], inverse.reshape(-1)


def vertex_values(vertices, faces, normals=None, *, radius=0.0, directions=False, weld_seams=True):
    """Per-vertex curvature channels for a bake: ``(values (n, T, 4) float64, result)``.

    Slot 0 = (H, K, k1, 0); with ``directions`` slot 1 = (d1, 0) and slot 2 = (d2, 0). With
    ``weld_seams`` the curvature is estimated on the mesh with coincident vertices merged and
    handed back to every copy. ``normals`` (n, 3) are used as the normal rays when given.
    """
    from ...core.curvature import principal_curvatures, principal_directions, vertex_curvature

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if weld_seams:
        uniq, inverse = weld(v)
    else:
        uniq, inverse = v, np.arange(len(v))
    wf = inverse[f]
    nrm = None
    if normals is not None:
        nrm = np.zeros((len(uniq), 3))
        np.add.at(nrm, inverse, np.asarray(normals, dtype=np.float64))
    res = vertex_curvature(uniq, wf, nrm, radius=radius)
    k1, _k2 = principal_curvatures(res.H, res.K)
    slots = 3 if directions else 1
    vals = np.zeros((len(uniq), slots, 4))
    vals[:, 0, 0], vals[:, 0, 1], vals[:, 0, 2] = res.H, res.K, k1
    if directions:
        d1, d2 = principal_directions(uniq, wf, res)
        vals[:, 1, :3], vals[:, 2, :3] = d1, d2
    return vals[inverse], res


def _align_corners(cvals, directions):
    """Per face, flip the direction slots of corners 1 and 2 that point against corner 0's."""
    if directions:
        for s in (1, 2):
            for k in (1, 2):
                flip = np.einsum("ij,ij->i", cvals[:, k, s, :3], cvals[:, 0, s, :3]) < 0
                cvals[flip, k, s] *= -1.0
    return cvals


# ---------------------------------------------------------------------------------------------
# shared GPU steps
# ---------------------------------------------------------------------------------------------


def jfa_steps(margin: int) -> list[int]:
    """Jump-flood step lengths for a margin of ``margin`` texels: powers of two from the largest
    below the margin down to 1, and one more pass of 1 (JFA+1, which mends the rare seed the
    coarse steps lose)."""
    if margin <= 0:
        return []
    steps = []
    s = 1 << int(np.floor(np.log2(margin)))
    while s >= 1:
        steps.append(s)
        s //= 2
    return steps + [1]


class _Gpu:
    """Owns what a bake makes on a host and frees it all at the end."""

    def __init__(self, host: Host):
        self.host = host
        self.made = []

    def keep(self, *objs):
        self.made += objs
        return objs[0] if len(objs) == 1 else objs

    def texture(self, w, h, data=None):
        return self.keep(self.host.texture(w, h, data))

    def framebuffer(self, targets, depth=False):
        return self.keep(self.host.framebuffer(targets, depth))

    def program(self, spec):
        return self.keep(self.host.program(spec))

    def mesh(self, program, attrs):
        return self.keep(self.host.mesh(program, attrs))

    def quad(self, program):
        return self.keep(self.host.fullscreen_mesh(program))

    def release(self):
        self.host.release(*reversed(self.made))
        self.made.clear()


BAND_TILE = 32  # texels per side of the banded margin's tiles
BAND_MAX_FRACTION = 0.6  # above this share of the texture the band is drawn as one full quad
# finding the band costs about 0.5 us a face on the CPU, a full-screen flood about 0.1 us a texel:
# below this many texels a face the full-screen passes are the cheaper (the dragon, 202k faces:
# 1024^2 0.24 s full screen against 0.30 s banded, 2048^2 0.69 s against 0.59 s on llvmpipe)
BAND_MIN_TEXELS_PER_FACE = 8


def margin_band(cuv, faces, width, height, margin, tile=None, max_fraction=None):
    """Where the margin of a UV raster can differ from the raster itself: a (tiles_y, tiles_x)
    mask of the ``tile``-texel tiles within ``margin`` + 2 texels of a border edge of the UV
    layout, or None when that is most of the texture (then a full-screen pass costs no more).

    A border edge is any edge except one shared by exactly two faces (same vertex indices, same
    UVs at both ends) that lie on opposite sides of it in UV space; so the union of the faces'
    UV triangles has its whole outline on border edges. A tile farther than the margin from
    every border edge lies wholly inside the union (each texel covered, its own seed) or wholly
    outside and farther than the margin from every covered texel (no seed): the jump flood
    leaves both as the raster wrote them, and reads them as such, so flooding only the band's
    tiles gives the full-screen result texel for texel."""
    tile = BAND_TILE if tile is None else tile
    max_fraction = BAND_MAX_FRACTION if max_fraction is None else max_fraction
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    m = len(f)
    uv = np.asarray(cuv, dtype=np.float32).astype(np.float64).reshape(m, 3, 2) * (width, height)
    a = f.T.reshape(-1)  # edge k of every face: corners k, k+1; the third corner k+2
    b = np.roll(f, -1, axis=1).T.reshape(-1)
    ua = uv.transpose(1, 0, 2).reshape(-1, 2)
    ub = np.roll(uv, -1, axis=1).transpose(1, 0, 2).reshape(-1, 2)
    uc = np.roll(uv, -2, axis=1).transpose(1, 0, 2).reshape(-1, 2)
    swap = a > b
    lo, hi = np.where(swap, b, a), np.where(swap, a, b)
    p = np.where(swap[:, None], ub, ua)  # the edge from its lower vertex index to its higher
    q = np.where(swap[:, None], ua, ub)
    e, w = q - p, uc - p
    side = np.sign(e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0])
    key = lo * (int(f.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    sk = key[order]
    n = len(sk)
    same_next = np.zeros(n, bool)
    same_next[:-1] = sk[1:] == sk[:-1]
    prev = np.concatenate([[False], same_next[:-1]])
    after = np.concatenate([same_next[1:], [False]])
    first = same_next & ~prev & ~after  # i, i + 1 are the key's only two edges
    i0 = order[np.flatnonzero(first)]
    i1 = order[np.flatnonzero(first) + 1]
    inner = (p[i0] == p[i1]).all(1) & (q[i0] == q[i1]).all(1) & (side[i0] * side[i1] < 0)
    border = np.ones(len(key), bool)
    border[i0[inner]] = border[i1[inner]] = False
    p, q = p[border], q[border]
    nx, ny = -(-width // tile), -(-height // tile)
    r = float(margin) + 2.0
    lo_xy = np.floor((np.minimum(p, q) - r) / tile)
    hi_xy = np.floor((np.maximum(p, q) + r) / tile)
    keep = (hi_xy[:, 0] >= 0) & (hi_xy[:, 1] >= 0) & (lo_xy[:, 0] < nx) & (lo_xy[:, 1] < ny)
    lo_xy = np.clip(lo_xy[keep], 0, (nx - 1, ny - 1)).astype(np.int64)
    hi_xy = np.clip(hi_xy[keep], 0, (nx - 1, ny - 1)).astype(np.int64) + 1
    diff = np.zeros((ny + 1) * (nx + 1), np.int64)  # 2D difference array of the tile rectangles
    for (ix, iy), sign in (
        ((lo_xy[:, 0], lo_xy[:, 1]), 1),
        ((hi_xy[:, 0], lo_xy[:, 1]), -1),
        ((lo_xy[:, 0], hi_xy[:, 1]), -1),
        ((hi_xy[:, 0], hi_xy[:, 1]), 1),
    ):
        diff += sign * np.bincount(iy * (nx + 1) + ix, minlength=diff.size)
    active = diff.reshape(ny + 1, nx + 1).cumsum(0).cumsum(1)[:ny, :nx] > 0
    return None if active.mean() > max_fraction else active


def tile_quads(active, width, height, tile=None):
    """Clip-space triangles (k, 2) float32 covering the ``active`` tiles, one quad per run of
    active tiles in a row."""
    tile = BAND_TILE if tile is None else tile
    ny, nx = active.shape
    pad = np.zeros((ny, 1), bool)
    step = np.diff(np.hstack([pad, active, pad]).astype(np.int8), axis=1)
    ry, rx0 = np.nonzero(step == 1)
    _, rx1 = np.nonzero(step == -1)
    x0 = rx0 * tile / width * 2.0 - 1.0
    x1 = np.minimum(rx1 * tile, width) / width * 2.0 - 1.0
    y0 = ry * tile / height * 2.0 - 1.0
    y1 = np.minimum((ry + 1) * tile, height) / height * 2.0 - 1.0
    quads = np.stack([x0, y0, x1, y0, x1, y1, x0, y0, x1, y1, x0, y1], axis=1)
    return quads.reshape(-1, 2).astype(np.float32)


def _zero_spec(n: int) -> ShaderSpec:
    """Zeros into ``n`` colour targets (the banded margin's textures, on its tiles only)."""
    outs = tuple(f"o{i}" for i in range(n))
    return ShaderSpec(
        name=f"caustic_zero{n}",
        vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
        fragment_source="void main() { " + " ".join(f"{o} = vec4(0.0);" for o in outs) + " }\n",
        vertex_in=(("vec2", "pos"),),
        fragment_out=outs,
        libraries=(),
    )


ZERO1, ZERO2 = _zero_spec(1), _zero_spec(2)


def _band_textures(g: _Gpu, active, width, height, targets):
    """The banded raster's targets: values (read only where the raster wrote them, so not
    cleared), the seeds and their copy (zeroed on the band's tiles and one tile around, all
    that the jump flood reads: its steps are at most the margin <= one tile), the values'
    copies (the result: cleared)."""
    host = g.host
    vals = [g.keep(host.texture_uncleared(width, height)) for _ in range(targets)]
    seeds = [g.keep(host.texture_uncleared(width, height)) for _ in range(2)]
    p_zero = g.program(ZERO2)
    host.draw(
        g.framebuffer(seeds), p_zero, g.mesh(p_zero, {"pos": tile_quads(_around(active), width, height)})
    )
    finals = [g.texture(width, height) for _ in range(targets)]
    return vals + seeds + finals


_JFA_CARRY = """
vec2 seed_of(vec4 t, ivec2 q)
{
  if (t.w >= 1.0) {
    return vec2(q);
  }
  float i = -t.w - 1.0;  // y * row + x, exact: row is a power of two, i < 2^24
  float y = floor(i / row);
  return vec2(i - y * row, y);
}

vec4 nearest_carried(ivec2 c, out bool own)
{
  ivec2 size = textureSize(tex_seed, 0);
  vec4 here_t = texelFetch(tex_seed, c, 0);
  own = here_t.w >= 1.0;
  if (own) {
    return here_t;
  }
  vec2 here = vec2(c);
  vec4 best = vec4(0.0);
  vec2 bs = vec2(0.0);
  float bd = 1e30;
  if (here_t.w < 0.0) {
    bs = seed_of(here_t, c);
    vec2 e = bs - here;
    bd = dot(e, e);
    best = here_t;
  }
  for (int dy = -1; dy <= 1; dy++) {
    for (int dx = -1; dx <= 1; dx++) {
      ivec2 q = c + ivec2(dx, dy) * step;
      if ((dx == 0 && dy == 0) || q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) {
        continue;
      }
      vec4 t = texelFetch(tex_seed, q, 0);
      if (t.w != 0.0) {
        vec2 s = seed_of(t, q);
        vec2 e = s - here;
        float d = dot(e, e);
        if (d < bd) {
          bd = d;
          best = t;
          bs = s;
        }
      }
    }
  }
  if (bd > reach2) {
    return vec4(0.0);
  }
  return vec4(best.xyz, -(bs.y * row + bs.x + 1.0));
}
"""


def _carry_spec(name: str, main: str, out: str) -> ShaderSpec:
    """A pass of the flood that carries the values with the seeds (``_JFA_CARRY`` + ``main``)."""
    return ShaderSpec(
        name=name,
        vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
        fragment_source=_JFA_CARRY + main,
        vertex_in=(("vec2", "pos"),),
        fragment_out=(out,),
        uniforms=(("int", "step"), ("float", "reach2"), ("float", "row")),
        samplers=("tex_seed",),
        libraries=(),
    )


JFA_CARRY_STEP = _carry_spec(
    "caustic_jfa_carry_step",
    "void main() { bool own; out_seed = nearest_carried(ivec2(gl_FragCoord.xy), own); }\n",
    "out_seed",
)

JFA_CARRY_LAST = _carry_spec(
    "caustic_jfa_carry_last",
    """void main()
{
  bool own;
  out_value = nearest_carried(ivec2(gl_FragCoord.xy), own);
  if (!own && out_value.w != 0.0) {
    out_value.w = 0.5;
  }
}
""",
    "out_value",
)

RASTER_TWICE = ShaderSpec(
    name="caustic_uv_values_twice",
    vertex_source="void main()\n{\n  w0 = a0;\n  gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0);\n}\n",
    fragment_source="void main()\n{\n  o0 = vec4(w0.xyz, 1.0);\n  o1 = o0;\n}\n",
    vertex_in=(("vec2", "uv"), ("vec4", "a0")),
    varyings=(("smooth", "vec4", "w0"),),
    fragment_out=("o0", "o1"),
    libraries=(),
)


def _around(active):
    """``active`` tiles and their eight neighbours."""
    near = active.copy()
    near[1:] |= active[:-1]
    near[:-1] |= active[1:]
    wide = near.copy()
    wide[:, 1:] |= near[:, :-1]
    wide[:, :-1] |= near[:, 1:]
    return wide


def _carry_row(width):
    return 1 << int(np.ceil(np.log2(width)))


def _carried_bake(g: _Gpu, attrs, active, width, height, margin):
    """The banded margin of a one-target bake (H, K, k1, flag) with the values carried along
    the flood instead of looked up through a seed texture: two textures instead of four. A
    texel's w is 1 where it is covered (its own seed), -(index + 1) of its nearest seed so far
    in the margin, 0 where no seed is near (index = y * row + x, row the power of two >= width:
    decoded with float steps only); the last pass writes 0.5 for the margin. Needs
    row * height <= 2^24 (see :func:`_carry_row`). Returns the result texture."""
    host = g.host
    steps = jfa_steps(int(margin))
    # the last pass writes into the texture the raster wrote first when the passes before it
    # are odd in number: that one is the result (cleared), the other only zeroed on the band
    result_first = (len(steps) - 1) % 2 == 1
    result = g.texture(width, height)
    scratch = g.keep(host.texture_uncleared(width, height))
    p_zero = g.program(ZERO1)
    host.draw(
        g.framebuffer([scratch]), p_zero, g.mesh(p_zero, {"pos": tile_quads(_around(active), width, height)})
    )
    ping, pong = (result, scratch) if result_first else (scratch, result)
    prog = g.program(RASTER_TWICE)
    host.draw(g.framebuffer([ping, pong]), prog, g.mesh(prog, attrs))
    tris = tile_quads(active, width, height)
    p_step, p_last = g.program(JFA_CARRY_STEP), g.program(JFA_CARRY_LAST)
    q_step, q_last = g.mesh(p_step, {"pos": tris}), g.mesh(p_last, {"pos": tris})
    src, dst = ping, pong
    reach2 = float(margin) ** 2
    for k, s in enumerate(steps):
        last = k == len(steps) - 1
        host.draw(
            g.framebuffer([dst]),
            p_last if last else p_step,
            q_last if last else q_step,
            uniforms={"step": s, "reach2": reach2, "row": float(_carry_row(width))},
            textures={"tex_seed": src},
        )
        src, dst = dst, src
    assert src is result
    return result


def _margin(g: _Gpu, sources, width, height, margin, seed=None, band=None):
    """Jump-flood ``sources`` (textures; flag in target 0's w) out to ``margin`` texels; returns
    the textures to read (the sources themselves for margin 0). ``seed``: a texture of the
    baked texels' own seeds (x, y, 1) when the bake wrote one, else it is made from the flags.
    The last step copies the values, so the passes are the steps alone.

    ``band``: ``(triangles, spare, finals)`` to flood only where :func:`margin_band` says the
    margin can differ from the raster: ``spare`` holds the same seeds as ``seed`` and ``finals``
    the same values as ``sources`` (the raster wrote them twice), so what the passes do not draw
    is already right in both ping-pong textures and in the result."""
    steps = jfa_steps(int(margin))
    if not steps:
        return sources
    host = g.host
    if seed is None:
        seed = g.texture(width, height)
        p_init = g.program(JFA_INIT)
        host.draw(g.framebuffer([seed]), p_init, g.quad(p_init), textures={"tex_src": sources[0]})
    p_step = g.program(JFA_STEP)
    if band is not None:
        tris, spare, finals = band
        q_step = g.mesh(p_step, {"pos": tris})
    else:
        spare = g.texture(width, height)
        q_step = g.quad(p_step)
    src, dst = seed, spare
    reach2 = float(margin) ** 2
    for s in steps[:-1]:
        host.draw(
            g.framebuffer([dst]),
            p_step,
            q_step,
            uniforms={"step": s, "reach2": reach2},
            textures={"tex_seed": src},
        )
        src, dst = dst, src
    p_last = g.program(_jfa_last(len(sources)))
    if band is not None:
        outs, q_last = list(finals), g.mesh(p_last, {"pos": tris})
    else:
        outs, q_last = [dst] + [g.texture(width, height) for _ in sources[1:]], g.quad(p_last)
    tex = {"tex_seed": src}
    tex.update({f"tex_v{i}": t for i, t in enumerate(sources)})
    host.draw(
        g.framebuffer(outs),
        p_last,
        q_last,
        uniforms={"step": steps[-1], "reach2": reach2},
        textures=tex,
    )
    return outs


def _read_result(host, textures, directions, stats):
    """Read the targets back into a :class:`UVCurvature` (vertex and selected-to-active layout).

    H, K, k1 and k2 are views of the one read-back buffer (k2 = 2H - k1 written over the flag
    channel once coverage and filled are taken from it): at 4096^2 every fresh plane costs more
    for its first touch of new memory than for the arithmetic."""
    t0 = host.read_texture_owned(textures[0])
    flag = t0[..., 3]
    filled = flag > 0
    coverage = np.greater_equal(flag, 1.0).astype(np.float32)
    H, K, k1, k2 = t0[..., 0], t0[..., 1], t0[..., 2], flag
    np.multiply(H, 2.0, out=k2)
    np.subtract(k2, k1, out=k2)
    np.copyto(k2, 0.0, where=~filled)
    res = UVCurvature(H=H, K=K, coverage=coverage, filled=filled, k1=k1, k2=k2, stats=stats)
    if directions:
        res.d1 = host.read_texture_owned(textures[1])[..., :3]
        res.d2 = host.read_texture_owned(textures[2])[..., :3]
    return res


# ---------------------------------------------------------------------------------------------
# own-UV bake
# ---------------------------------------------------------------------------------------------


def bake_uv_curvature(
    host: Host,
    vertices,
    normals,
    uv,
    faces,
    size=1024,
    margin: int = 16,
    origin=None,
    max_step: float = 2.0,
    min_cos: float = 0.5,
    *,
    method: str = "vertex",
    outputs=("H", "K"),
    radius: float = 0.0,
    band: bool = True,
) -> UVCurvature:
    """Bake the curvature of a triangle mesh into its UV layout on ``host``.

    ``vertices`` (n, 3) world positions, ``normals`` (n, 3) vertex normals (smooth shading; the
    normal rays), ``uv`` (n, 2) per vertex or (m, 3, 2) per face corner (Blender's loops: needed
    wherever a vertex sits on a seam), ``faces`` (m, 3). ``size``: an int (square) or
    (width, height). ``outputs``: any of H, K, k1, k2, d1, d2 (only the direction textures cost
    extra). ``radius``: the curvature's scale in scene units (see
    :func:`caustic_addon.core.curvature.vertex_curvature`). ``method``: "vertex" (default,
    interpolated per-vertex curvature) or "texel" (per-texel triplets; H and K only, no radius).
    ``origin``, ``max_step``, ``min_cos``: the texel method's local origin and neighbour tests.
    ``band``: flood the margin only on the tiles near the UV islands' border edges
    (:func:`margin_band`; the same texels as the full-screen passes) where the texture has
    enough texels a face for that to pay; False: full screen.
    """
    if method not in METHODS:
        raise ValueError(f"unknown UV bake method {method!r}: use one of {METHODS}")
    width, height = _size(size)
    outputs = _check_outputs(outputs)
    cpos, cnrm, cuv = corner_arrays(vertices, normals, uv, faces)
    if cpos.size == 0:
        raise ValueError("the mesh has no faces")
    if not (np.isfinite(cpos).all() and np.isfinite(cnrm).all() and np.isfinite(cuv).all()):
        raise ValueError("the mesh has non-finite positions, normals or UVs")
    if method == "texel":
        if set(outputs) - {"H", "K"} or radius:
            raise ValueError("the texel method bakes H and K at radius 0 only")
        return _bake_texel(host, cpos, cnrm, cuv, width, height, margin, origin, max_step, min_cos)
    directions = bool(set(outputs) & set(DIRECTIONS))
    vals, res = vertex_values(vertices, faces, normals, radius=radius, directions=directions)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    cvals = _align_corners(vals[f], directions)  # (m, 3, T, 4)
    targets = cvals.shape[2]
    attrs = {"uv": cuv.reshape(-1, 2).astype(np.float32)}
    for i in range(targets):
        attrs[f"a{i}"] = cvals[:, :, i].reshape(-1, 4).astype(np.float32)
    banded = band and 0 < margin <= BAND_TILE and width * height >= BAND_MIN_TEXELS_PER_FACE * len(f)
    active = margin_band(cuv, f, width, height, margin) if banded else None
    g = _Gpu(host)
    try:
        stats = {"method": "vertex", "radius": float(radius), "invalid_vertices": int((~res.valid).sum())}
        if active is not None and targets == 1 and _carry_row(width) * height <= 1 << 24:
            out = _carried_bake(g, attrs, active, width, height, margin)
            return _read_result(host, [out], directions, stats)
        if active is None:
            texs = [g.texture(width, height) for _ in range(targets + 1)]  # values and the seeds
            extra = None
        else:
            texs = _band_textures(g, active, width, height, targets)
            extra = (tile_quads(active, width, height), texs[targets + 1], texs[targets + 2 :])
        if active is None or len(texs) <= MAX_TARGETS:
            passes = [(texs, _values_raster(targets, active is not None))]
        else:  # the copies in a second draw
            k = targets + 1
            passes = [(texs[:k], _values_raster(targets)), (texs[k:], _values_raster(targets, True, False))]
        for targets_of, spec in passes:
            prog = g.program(spec)
            host.draw(g.framebuffer(targets_of), prog, g.mesh(prog, attrs))
        outs = _margin(g, texs[:targets], width, height, margin, seed=texs[targets], band=extra)
        return _read_result(host, outs, directions, stats)
    finally:
        g.release()


def _bake_texel(host, cpos, cnrm, cuv, width, height, margin, origin, max_step, min_cos):
    if origin is None:
        origin = 0.5 * (cpos.reshape(-1, 3).min(0) + cpos.reshape(-1, 3).max(0))
    foot = face_footprint(cpos, cuv, width, height)
    m = len(cpos)
    attrs = {
        "uv": cuv.reshape(-1, 2).astype(np.float32),
        "position": (cpos - np.asarray(origin, np.float64)).reshape(-1, 3).astype(np.float32),
        "normal": cnrm.reshape(-1, 3).astype(np.float32),
        "footprint": np.repeat(foot, 3).astype(np.float32).reshape(3 * m, 1),
    }
    g = _Gpu(host)
    try:
        t_pos, t_nrm, t_a = (g.texture(width, height) for _ in range(3))
        fb_geo, fb_a = g.framebuffer([t_pos, t_nrm]), g.framebuffer([t_a])
        p_raster, p_curv = g.program(RASTER), g.program(CURVATURE)
        mesh = g.mesh(p_raster, attrs)
        quad = g.quad(p_curv)
        host.clear(fb_geo)
        host.draw(fb_geo, p_raster, mesh)
        host.clear(fb_a)
        host.draw(
            fb_a,
            p_curv,
            quad,
            uniforms={"max_step": max_step, "min_cos": min_cos},
            textures={"tex_pos": t_pos, "tex_nrm": t_nrm},
        )
        own = host.read_texture(t_a)
        out = host.read_texture(_margin(g, [t_a], width, height, margin)[0]) if margin else own
    finally:
        g.release()
    return UVCurvature(
        H=np.ascontiguousarray(out[..., 0]),
        K=np.ascontiguousarray(out[..., 1]),
        coverage=(own[..., 3] > 0).astype(np.float32),
        filled=out[..., 3] > 0,
        triplets=own[..., 2].astype(np.int8),
        stats={"method": "texel"},
    )


# ---------------------------------------------------------------------------------------------
# selected to active
# ---------------------------------------------------------------------------------------------

DATA_WIDTH = 2048  # texels per row of the BVH and value textures


def _data_texture(g: _Gpu, rows: np.ndarray):
    """(k, 4) float32 rows as a DATA_WIDTH-wide texture (index i at (i % W, i // W))."""
    k = max(1, len(rows))
    h = -(-k // DATA_WIDTH)
    data = np.zeros((h * DATA_WIDTH, 4), np.float32)
    data[: len(rows)] = rows
    return g.texture(DATA_WIDTH, h, data.reshape(h, DATA_WIDTH, 4))


class _Source:
    """A source mesh ready for the ray-cast pass: its BVH and per-vertex values as rows."""

    def __init__(self, vertices, faces, values, leaf_size=4):
        from ...core.bvh import build_bvh

        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(v) >= 2**24:
            raise ValueError("the source has more than 16.7 million vertices")
        self.bvh = bvh = build_bvh(v, f, leaf_size)
        self.values = np.asarray(values, dtype=np.float32).reshape(len(v), -1, 4)
        nodes = np.zeros((2 * len(bvh.node_min), 4), np.float32)
        empty = bvh.node_min[:, 0] > bvh.node_max[:, 0]
        nodes[0::2, :3] = np.where(empty[:, None], 1e30, bvh.node_min)
        nodes[1::2, :3] = np.where(empty[:, None], -1e30, bvh.node_max)
        slots = bvh.triangles
        tris = np.zeros((3 * len(slots), 4), np.float32)
        real = np.flatnonzero(slots >= 0)
        corners = f[slots[real]]
        for k in range(3):
            tris[3 * real + k, :3] = v[corners[:, k]] - bvh.origin
            tris[3 * real + k, 3] = corners[:, k]
        tris[3 * np.flatnonzero(slots < 0), 3] = -1.0  # padding: the leaf's loop stops there
        self.nodes, self.tris = nodes, tris

    def cast(self, g: _Gpu, t_origin, t_dir, width, height, directions):
        """The ray-cast pass over ray textures (origin.xyz, flag) and (direction.xyz, t_max),
        positions relative to ``bvh.origin``; returns the value textures and, last, the hit
        texels' jump-flood seeds."""
        targets = self.values.shape[1]
        t_nodes, t_tris = _data_texture(g, self.nodes), _data_texture(g, self.tris)
        t_vals = _data_texture(g, self.values.reshape(-1, 4))
        outs = [g.texture(width, height) for _ in range(targets + 1)]  # values and the seeds
        fb = g.framebuffer(outs)
        prog = g.program(_ray_cast(targets, directions))
        quad = g.quad(prog)
        g.host.draw(
            fb,
            prog,
            quad,
            uniforms={
                "first_leaf": self.bvh.first_leaf,
                "leaf_size": self.bvh.leaf_size,
                "data_width": DATA_WIDTH,
            },
            textures={
                "tex_origin": t_origin,
                "tex_dir": t_dir,
                "tex_nodes": t_nodes,
                "tex_tris": t_tris,
                "tex_vals": t_vals,
            },
        )
        return outs


def gpu_ray_cast(host: Host, vertices, faces, values, origins, directions, t_max, leaf_size=4):
    """The selected-to-active ray cast on its own, for given rays (world space): the nearest hit
    of each ray (two-sided, 0 <= t <= t_max) on the mesh, and there the barycentric mix of the
    per-vertex ``values`` (n, 3) (the fourth channel carries the hit flag). Returns
    ``(hit (k,) bool, value (k, 3))``; the k rays are laid out in a square texture."""
    vals = np.zeros((len(vertices), 1, 4))
    vals[:, 0, :3] = np.asarray(values, dtype=np.float64).reshape(len(vertices), 3)
    src = _Source(vertices, faces, vals, leaf_size)
    o = np.asarray(origins, dtype=np.float64) - src.bvh.origin
    d = np.asarray(directions, dtype=np.float64)
    k = len(o)
    side = max(2, int(np.ceil(np.sqrt(k))))
    ro = np.zeros((side * side, 4), np.float32)
    rd = np.zeros((side * side, 4), np.float32)
    ro[:k, :3], ro[:k, 3] = o, 1.0
    rd[:k, :3], rd[:k, 3] = d, np.broadcast_to(np.asarray(t_max, dtype=np.float64), (k,))
    g = _Gpu(host)
    try:
        t_o = g.texture(side, side, ro.reshape(side, side, 4))
        t_d = g.texture(side, side, rd.reshape(side, side, 4))
        out = host.read_texture(src.cast(g, t_o, t_d, side, side, False)[0]).reshape(-1, 4)[:k]
    finally:
        g.release()
    return out[:, 3] > 0, out[:, :3]


def bake_selected_to_active(
    host: Host,
    target_vertices,
    target_normals,
    target_uv,
    target_faces,
    source_vertices,
    source_faces,
    size=1024,
    margin: int = 16,
    *,
    extrusion: float = 0.0,
    max_ray_distance: float = 0.0,
    cage_vertices=None,
    source_normals=None,
    outputs=("H", "K"),
    radius: float = 0.0,
    leaf_size: int = 4,
) -> UVCurvature:
    """Bake the curvature of a source (high-poly) mesh onto a target (low-poly) mesh's UV layout.

    Each texel of the target casts a ray as Blender's Selected to Active bake does: from the
    target's point pushed out by ``extrusion`` along its normal, against the normal, at most
    ``max_ray_distance`` far (0: no limit); with ``cage_vertices`` (the target's vertices moved,
    same topology) from the cage's matching point towards the target's point instead (extrusion
    is ignored). The nearest hit on the source, from either side, gives the texel the source's
    per-vertex curvature there (:func:`vertex_values`: ``radius``, ``source_normals``), linearly
    interpolated. Texels whose ray misses get no value (coverage 0) and take the nearest hit's
    values when within ``margin``. All positions are world space; the work is float32 about the
    source's bounding-box centre.
    """
    width, height = _size(size)
    outputs = _check_outputs(outputs)
    tf = np.asarray(target_faces, dtype=np.int64).reshape(-1, 3)
    tv = np.asarray(target_vertices, dtype=np.float64)
    tn = np.asarray(target_normals, dtype=np.float64)
    sv = np.asarray(source_vertices, dtype=np.float64)
    sf = np.asarray(source_faces, dtype=np.int64).reshape(-1, 3)
    if tf.size == 0 or sf.size == 0:
        raise ValueError("the target and the source need faces")
    if not (np.isfinite(tv).all() and np.isfinite(tn).all() and np.isfinite(sv).all()):
        raise ValueError("the target or the source has non-finite positions or normals")
    if extrusion < 0 or max_ray_distance < 0 or not np.isfinite(extrusion + max_ray_distance):
        raise ValueError("extrusion and max ray distance must be 0 or positive")
    cuv = corner_uv(target_uv, tf, len(tv))
    if not np.isfinite(cuv).all():
        raise ValueError("the target has non-finite UVs")
    cage = None
    if cage_vertices is not None:
        cage = np.asarray(cage_vertices, dtype=np.float64)
        if cage.shape != tv.shape or not np.isfinite(cage).all():
            raise ValueError(f"the cage must have the target's {len(tv)} vertices, finite")
    directions = bool(set(outputs) & set(DIRECTIONS))
    vals, res = vertex_values(sv, sf, source_normals, radius=radius, directions=directions)
    source = _Source(sv, sf, vals, leaf_size)
    # ray length: the limit, else the whole scene's diagonal and the extrusion
    allv = np.vstack([tv, sv] + ([cage] if cage is not None else []))
    diag = float(np.linalg.norm(allv.max(0) - allv.min(0)))
    ray_length = max_ray_distance if max_ray_distance > 0 else 2.0 * diag + 2.0 * extrusion + 1.0
    origin = source.bvh.origin
    attrs = {
        "uv": cuv.reshape(-1, 2).astype(np.float32),
        "position": (tv - origin)[tf].reshape(-1, 3).astype(np.float32),
        "normal": tn[tf].reshape(-1, 3).astype(np.float32),
        "cage": ((cage if cage is not None else tv) - origin)[tf].reshape(-1, 3).astype(np.float32),
    }
    g = _Gpu(host)
    try:
        t_o, t_d = g.texture(width, height), g.texture(width, height)
        fb_rays = g.framebuffer([t_o, t_d])
        p_rays = g.program(TARGET_RASTER)
        mesh = g.mesh(p_rays, attrs)
        host.draw(
            fb_rays,
            p_rays,
            mesh,
            uniforms={
                "extrusion": float(extrusion),
                "ray_length": float(ray_length),
                "use_cage": int(cage is not None),
            },
        )
        outs = source.cast(g, t_o, t_d, width, height, directions)
        covered = host.read_texture(t_o)[..., 3] > 0
        final = _margin(g, outs[:-1], width, height, margin, seed=outs[-1])
        stats = {
            "method": "selected_to_active",
            "radius": float(radius),
            "invalid_vertices": int((~res.valid).sum()),
            "bvh_leaves": source.bvh.first_leaf,
        }
        out = _read_result(host, final, directions, stats)
    finally:
        g.release()
    out.covered = covered
    hits = out.coverage > 0
    out.stats["hit_fraction"] = float(hits.sum() / max(1, covered.sum()))
    return out
