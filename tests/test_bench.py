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


def test_bench_gpu_round_trips_its_scenes_and_runs_on_saved_data(tmp_path, capsys):
    """'bench gpu' needs only the saved scenes and numpy bakes: the ball's scene file loads back
    to the same arrays, and a run at 64^2 rays prints its row with an L1 against a numpy bake
    saved (here, into tmp_path) by --make-data."""
    import pytest

    from caustic_addon.bench import gpu as bg
    from caustic_addon.core import caustic_scenes as cs

    try:
        import moderngl  # noqa: F401
    except ImportError:
        pytest.skip("moderngl is not installed")
    sc = cs.sphere_scene("POINT", segments=24, rings=12)
    bg.save_scene(tmp_path / "s.npz", sc)
    back = bg.load_scene(tmp_path / "s.npz")
    assert np.array_equal(back.glasses[0].vertices, sc.glasses[0].vertices)
    assert np.array_equal(back.glasses[0].faces, sc.glasses[0].faces)
    assert back.light.kind == "POINT" and np.allclose(back.light.position, sc.light.position)
    assert np.array_equal(back.receiver.uv, sc.receiver.uv)
    assert (
        bench_main(["gpu", "--make-data", "--scenes", "ball", "--ref-rays", "64", "--data", str(tmp_path)])
        == 0
    )
    capsys.readouterr()
    assert (
        bench_main(
            [
                "gpu",
                "--scenes",
                "ball",
                "--rays",
                "64",
                "--ref-rays",
                "64",
                "--repeat",
                "1",
                "--data",
                str(tmp_path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    row = [ln for ln in out.splitlines() if ln.strip().startswith("ball")]
    assert len(row) == 1 and "64²" in row[0], out
    l1 = float(row[0].split("%")[0].split()[-1])
    assert l1 < 5.0, row  # the GPU bake of the saved ball against its saved numpy bake


def test_bench_caustics_several_receivers_section(capsys):
    """`bench caustics` prints the several-receivers rows: CPU time as a ratio to one receiver and
    each image's L1 against the photon trace with both receivers (tiny sizes here)."""
    from caustic_addon.bench.caustics import receivers_section

    rows = receivers_section(16, 32, photons=128, rounds=1, gpu=("moderngl",))
    out = capsys.readouterr().out
    assert "table + backdrop at once" in out and "at once / table alone" in out
    assert "the same on the GPU host moderngl" in out or "moderngl: unavailable" in out
    assert [r["bake"] for r in rows] == ["table alone", "backdrop alone", "table + backdrop at once"]
    both = rows[2]
    assert both["ratio"] > 0 and np.isfinite(both["l1_Table"]) and np.isfinite(both["l1_Backdrop"])
    # the table baked alone keeps the light the backdrop takes first: far from the scene with both
    assert rows[0]["l1_Table"] > 5 * both["l1_Table"]
