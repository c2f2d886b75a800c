"""The benchmark's mesh readers and a smoke run that needs no shared models."""

import gzip

import numpy as np

from caustic_addon.bench import main as bench_main
from caustic_addon.bench.models import load_mesh
from caustic_addon.core import surfaces as S


def _write_obj(path, V, F):
    with open(path, "w") as fh:
        fh.write("# test\n")
        for v in V:
            fh.write(f"v {v[0]!r} {v[1]!r} {v[2]!r}\n")
        fh.write("vt 0 0\n")
        for f in F:
            fh.write("f " + " ".join(f"{i + 1}/1" for i in f) + "\n")


def _ply_bytes(V, F, binary):
    head = (
        f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\ncomment t\n"
        f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    if not binary:
        body = "".join(f"{x} {y} {z} 7\n" for x, y, z in V.astype(np.float32))
        body += "".join(f"3 {a} {b} {c}\n" for a, b, c in F)
        return head + body.encode()
    vdt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1")])
    va = np.zeros(len(V), vdt)
    va["x"], va["y"], va["z"] = V.T
    fdt = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
    fa = np.zeros(len(F), fdt)
    fa["n"], fa["i"] = 3, F
    return head + va.tobytes() + fa.tobytes()


def test_readers_round_trip(tmp_path):
    m = S.icosphere(1)
    V, F = m.vertices, m.faces
    _write_obj(tmp_path / "a.obj", V, F)
    V2, F2 = load_mesh(tmp_path / "a.obj")
    assert np.array_equal(F2, F) and np.allclose(V2, V)
    for binary in (False, True):
        data = _ply_bytes(V, F, binary)
        (tmp_path / "b.ply").write_bytes(data)
        (tmp_path / "c.ply.gz").write_bytes(gzip.compress(data))
        for name in ("b.ply", "c.ply.gz"):
            V3, F3 = load_mesh(tmp_path / name)
            assert np.array_equal(F3, F), (binary, name)
            assert np.allclose(V3, V, atol=1e-6)


def test_obj_polygons_and_negative_indices(tmp_path):
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n")
    V, F = load_mesh(tmp_path / "q.obj")
    assert V.shape == (4, 3) and F.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_bench_quick_without_models(tmp_path, capsys):
    rc = bench_main(["curvature", "--quick", "--repeat", "1", "--models", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "cotan" in out and "angle-defect" in out and "dini 32x32 (paper)" in out
    assert "bunny" in out and "not found, skipped" in out


def test_bench_unknown_name():
    assert bench_main(["nope"]) == 2
