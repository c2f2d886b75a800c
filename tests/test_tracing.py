"""The tracer's mesh preparation: smoothing patches (faces joined through shared vertices) and
the Embree mesh handed over by array copies."""

import numpy as np
import pytest

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import tracing as T


def _patches_by_walk(faces):
    """Reference: a plain union-find over the vertices, one face at a time, labels 0..k-1 in
    order of each patch's first face."""
    parent = {}

    def find(x):
        parent.setdefault(x, x)
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b, c in faces.tolist():
        for u, w in ((a, b), (a, c)):
            ru, rw = find(u), find(w)
            if ru != rw:
                parent[max(ru, rw)] = min(ru, rw)
    label, out = {}, []
    for a, _, _ in faces.tolist():
        out.append(label.setdefault(find(a), len(label)))
    return np.array(out)


def _split_sphere(rng):
    """A UV sphere with a third of its faces on their own copies of the vertices (sharp edges),
    plus a second sphere, isolated faces and unused vertex indices, the faces shuffled."""
    _, f, _ = cs.uv_sphere(0.5, 24, 12)
    nv = int(f.max()) + 1
    f = f.copy()
    f[rng.random(len(f)) < 0.3] += nv
    other = f + 3 * nv
    lone = 6 * nv + 10 + np.arange(3 * 40).reshape(-1, 3)
    every = np.concatenate([f, other, lone, [[7, 7, 7]]])
    return every[rng.permutation(len(every))]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_smoothing_patches_are_the_vertex_connected_faces_in_order_of_first_face(seed):
    f = _split_sphere(np.random.default_rng(seed))
    got = T.face_components(f)
    want = _patches_by_walk(f)
    assert want.max() > 40  # many patches: the split faces, the lone faces, two spheres
    np.testing.assert_array_equal(got, want)


def test_smoothing_patches_of_a_closed_mesh_and_of_no_faces():
    _, f, _ = cs.uv_sphere(0.5, 32, 16)
    np.testing.assert_array_equal(T.face_components(f), np.zeros(len(f), np.int64))
    assert T.face_components(np.zeros((0, 3), np.int64)).shape == (0,)


@pytest.mark.skipif(not T.have_embree(), reason="needs embreex")
def test_embree_gets_the_mesh_by_array_copies_with_the_same_hits_as_embreex_builds(monkeypatch):
    v, f, n = cs.uv_sphere(0.5, 64, 32, center=(0.0, 0.0, 1.0))
    v = v + np.random.default_rng(3).normal(scale=1e-3, size=v.shape)  # no symmetry to lean on
    rng = np.random.default_rng(4)
    o = rng.normal(size=(20000, 3)) * 0.3 + [0.0, 0.0, 3.0]
    d = rng.normal(size=(20000, 3)) * 0.15 + [0.0, 0.0, -1.0]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o[:2000] = v[f[:2000, 0]] + [0.0, 0.0, 2.0]  # rays straight at vertices and edges
    d[:2000] = (v[f[:2000, 0]] - o[:2000]) / 2.0
    fast = T.MeshTracer(v, f, n)
    if not fast.fast_mesh:
        pytest.skip("this platform's embreex hands over no library for ctypes")
    monkeypatch.setattr(T, "FAST_MESH", False)
    slow = T.MeshTracer(v, f, n)
    assert not slow.fast_mesh
    a, b = fast.intersect(o, d), slow.intersect(o, d)
    assert a["hit"].sum() > 5000
    for k in ("prim", "t", "b", "ns", "ng"):
        np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.skipif(not T.have_embree(), reason="needs embreex")
def test_a_mesh_seeing_fewer_rays_than_triangles_gets_the_quick_build_with_the_same_hits():
    v, f, n = cs.uv_sphere(0.5, 96, 48, center=(0.0, 0.0, 1.0))
    v = v + np.random.default_rng(5).normal(scale=1e-3, size=v.shape)
    rng = np.random.default_rng(6)
    o = rng.normal(size=(20000, 3)) * 0.3 + [0.0, 0.0, 3.0]
    d = rng.normal(size=(20000, 3)) * 0.15 + [0.0, 0.0, -1.0]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    quick = T.MeshTracer(v, f, n, queries=len(f) - 1)
    if not quick.fast_mesh:
        pytest.skip("this platform's embreex hands over no library for ctypes")
    assert quick.quick_build
    standard = T.MeshTracer(v, f, n, queries=len(f))
    assert not standard.quick_build and not T.MeshTracer(v, f, n).quick_build
    a, b = quick.intersect(o, d), standard.intersect(o, d)
    assert a["hit"].sum() > 5000
    for k in ("prim", "t", "b", "ns", "ng"):
        np.testing.assert_array_equal(a[k], b[k])
