"""``bench curvature --gpu``: the UV-bake rows, their box projection and their truth per texel."""

import numpy as np
import pytest
from gpu_hosts import host_or_skip

from caustic_addon.bench import gpu_uv
from caustic_addon.bench import main as bench_main
from caustic_addon.core import surfaces as S
from caustic_addon.gpu.passes.uv_curvature import bake_uv_curvature


def test_box_projection_stays_in_its_cells():
    m = S.icosphere(3)
    uv = gpu_uv.box_projection_uv(m.vertices, m.faces)
    assert uv.shape == (len(m.faces), 3, 2)
    cell = np.floor(uv * 3).astype(int)
    # the three corners of a face share one cell, and only the 3 x 2 cells are used
    assert (cell == cell[:, :1]).all()
    assert cell[..., 0].max() <= 2 and cell[..., 1].max() <= 1 and cell.min() >= 0
    assert len({tuple(c) for c in cell[:, 0]}) == 6


def test_box_projection_bake_of_a_sphere_is_one_over_r():
    # The layout the bunny and dragon rows use, on a mesh whose truth is known.
    host = host_or_skip("moderngl")
    m = S.icosphere(4, R=2.0)
    uv = gpu_uv.box_projection_uv(m.vertices, m.faces)
    r = bake_uv_curvature(host, m.vertices, m.normals, uv, m.faces, size=256, margin=0)
    cov = r.coverage > 0
    assert 0.2 < cov.mean() < 2 / 3
    assert np.median(r.H[cov]) == pytest.approx(0.5, rel=0.01)
    assert np.median(r.K[cov]) == pytest.approx(0.25, rel=0.02)


def test_texel_truth_of_the_torus_follows_v():
    m = S.torus(8, 8, 1.0, 0.4)
    H, K = gpu_uv.texel_truth(m, 4)
    v = 2 * np.pi * (np.arange(4) + 0.5) / 4
    assert np.allclose(K[:, 0], np.cos(v) / (0.4 * (1 + 0.4 * np.cos(v))))
    assert np.allclose(H[:, 3], H[:, 0]) and H[0, 0] > H[2, 0]
    assert gpu_uv.texel_truth(S.saddle(4, 4), 4) is None


def test_bench_quick_gpu_rows(tmp_path, capsys):
    host_or_skip("moderngl")
    rc = bench_main(["curvature", "--quick", "--repeat", "1", "--gpu", "--models", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    lines = out.splitlines()
    rows = [ln for ln in lines if " uv128 mgl " in ln or " uv256 mgl " in ln]
    assert len(rows) == 4  # sphere and torus of the finest quick grid, two sizes
    # the GPU rows sit right after their mesh's own rows
    i = next(k for k, ln in enumerate(lines) if ln.startswith("torus 32x32") and "angle-defect" in ln)
    assert lines[i + 1].startswith("torus 32x32") and " uv128 " in lines[i + 1]
    sphere = next(ln for ln in rows if ln.startswith("sphere 32x32") and " uv256 mgl " in ln)
    h_med = float(sphere.split()[6])  # mesh, size, faces, method (2 words), ms, H med
    assert 0 < h_med < 5e-3  # measured 2.2e-3 (32x32 mesh, first-order inside each triangle)
