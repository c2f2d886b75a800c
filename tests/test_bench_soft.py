"""`bench soft` runs end to end (tiny sizes): the table with samples, cost ratio and L1 per light."""

import re

from caustic_addon.bench import soft_lights


def test_bench_soft_tiny(capsys):
    assert soft_lights.main(["--size", "32", "--rays", "24", "--dense", "2", "--dense-rays", "24"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert [r.split("|")[1].strip() for r in rows] == list(soft_lights.soft_scenes())
    for r in rows:
        cells = [c.strip() for c in r.split("|")[1:-1]]
        assert int(cells[1]) > 1  # light samples
        assert re.fullmatch(r"[0-9.]+%", cells[5])
