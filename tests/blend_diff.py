"""Which fields of a .blend file two saves differ in: block headers and SDNA struct fields.

A .blend is a 12-byte header, then blocks: code (4), length (4), the block's memory address when it
was written (pointer size), SDNA struct index (4), count (4), then the data: ``count`` structs of
that SDNA type. The DNA1 block describes every struct (field types and names; ``*name`` is a
pointer). :func:`differing_fields` names the field behind every byte where two files differ, so a
test can say exactly what differs (e.g. only memory addresses).
"""

from __future__ import annotations

import re
import struct

import numpy as np


def _blocks(buf):
    assert buf[:7] == b"BLENDER", buf[:12]
    ps = 8 if buf[7:8] == b"-" else 4
    pos, out = 12, []
    while pos < len(buf):
        code = buf[pos : pos + 4]
        (ln,) = struct.unpack("<i", buf[pos + 4 : pos + 8])
        (sdna, count) = struct.unpack("<ii", buf[pos + 8 + ps : pos + 16 + ps])
        out.append((code, pos, pos + 16 + ps, ln, sdna, count))
        if code == b"ENDB":
            break
        pos += 16 + ps + ln
    return ps, out


def _sdna(buf, blocks):
    dna = next(b for b in blocks if b[0] == b"DNA1")
    d = buf[dna[2] : dna[2] + dna[3]]
    pos = 8  # "SDNA" "NAME"

    def strings(pos):
        (n,) = struct.unpack("<i", d[pos : pos + 4])
        pos += 4
        out = []
        for _ in range(n):
            end = d.index(b"\0", pos)
            out.append(d[pos:end].decode())
            pos = end + 1
        return out, (pos + 3) & ~3

    names, pos = strings(pos)
    types, pos = strings(pos + 4)  # "TYPE"
    pos += 4  # "TLEN"
    tlen = struct.unpack(f"<{len(types)}h", d[pos : pos + 2 * len(types)])
    pos = (pos + 2 * len(types) + 3) & ~3
    pos += 4  # "STRC"
    (n,) = struct.unpack("<i", d[pos : pos + 4])
    pos += 4
    structs = []
    for _ in range(n):
        t, nf = struct.unpack("<hh", d[pos : pos + 4])
        pos += 4
        f = struct.unpack(f"<{2 * nf}h", d[pos : pos + 4 * nf])
        pos += 4 * nf
        structs.append((t, [(f[2 * i], names[f[2 * i + 1]]) for i in range(nf)]))
    return types, tlen, structs


def _field_at(offset, sidx, types, tlen, structs, ps, prefix=""):
    """The (dotted name, is_pointer) of the field covering ``offset`` in struct ``sidx``."""
    by_type = {t: i for i, (t, _) in enumerate(structs)}
    t, fields = structs[sidx]
    offset %= max(tlen[t], 1)
    at = 0
    for ft, name in fields:
        dims = [int(x) for x in re.findall(r"\[(\d+)\]", name)]
        n = int(np.prod(dims)) if dims else 1
        pointer = name.startswith("*") or name.startswith("(*")
        size = (ps if pointer else tlen[ft]) * n
        if at <= offset < at + size:
            base = re.sub(r"\[.*", "", name)
            if not pointer and ft in by_type:
                return _field_at(
                    (offset - at) % tlen[ft], by_type[ft], types, tlen, structs, ps, prefix + base + "."
                )
            return prefix + base, pointer
        at += size
    return prefix + "<padding>", False


def differing_fields(path_a, path_b):
    """{(block code, struct, field, is_pointer): bytes} where files ``path_a`` and ``path_b``
    (the same length) differ; a block header's address field is ('<code>', 'header', 'address')."""
    a = open(path_a, "rb").read()
    b = open(path_b, "rb").read()
    assert len(a) == len(b)
    ps, blocks = _blocks(a)
    types, tlen, structs = _sdna(a, blocks)
    diff = np.nonzero(np.frombuffer(a, np.uint8) != np.frombuffer(b, np.uint8))[0]
    out: dict = {}
    starts = np.array([blk[1] for blk in blocks])
    for i in diff:
        code, start, dstart, ln, sdna, _ = blocks[int(np.searchsorted(starts, i, side="right")) - 1]
        c = code.rstrip(b"\0").decode(errors="replace")
        if i < dstart:
            key = (
                c,
                "header",
                "address" if 8 <= i - start < 8 + ps else f"byte {i - start}",
                8 <= i - start < 8 + ps,
            )
        else:
            name, ptr = _field_at(i - dstart, sdna, types, tlen, structs, ps)
            key = (c, types[structs[sdna][0]], name, ptr)
        out[key] = out.get(key, 0) + 1
    return out
