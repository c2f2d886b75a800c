"""`bench soft` runs end to end (tiny sizes): the table with samples, cost ratio and L1 per light."""

import re

from caustic_addon.bench import soft_lights


def test_bench_soft_tiny(capsys):
    args = ["--size", "32", "--rays", "24", "--dense", "2", "--dense-rays", "24", "--photons", "32"]
    assert soft_lights.main(args) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert [r.split("|")[1].strip() for r in rows] == list(soft_lights.soft_scenes())
    for r in rows:
        cells = [c.strip() for c in r.split("|")[1:-1]]
        assert int(cells[1]) > 1  # light samples
        assert re.fullmatch(r"[0-9]+x[0-9]+", cells[2])  # footprint shifts per sample
        assert float(cells[5]) > 0 and float(cells[6]) > 0  # CPU and wall time against the ideal light
        assert re.fullmatch(r"[0-9.]+%", cells[7])
        assert re.fullmatch(r"[0-9.]+%", cells[8]) and re.fullmatch(r"[0-9.]+%", cells[9])  # photons
