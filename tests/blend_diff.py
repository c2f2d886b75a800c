"""Which fields of a .blend file two saves differ in: block headers and SDNA struct fields.

A .blend is a 12-byte header, then blocks: code (4), length (4), the block's memory address when it
was written (pointer size), SDNA struct index (4), count (4), then the data: ``count`` structs of
that SDNA type. The DNA1 block describes every struct (field types and names; ``*name`` is a
pointer). :func:`unexplained_differences` names the field behind every byte where two saves
differ, so a test can say exactly what differs, and drops what relocation explains: a block
written at another address, and every pointer that moved with the block it points into (the
same block, the same offset in it).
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


def _field_span(offset, sidx, types, tlen, structs, ps, prefix="", base_at=0):
    """(dotted name, is_pointer, where the field's value starts) for the byte at ``offset`` of
    struct ``sidx`` (or of an array of them); a pointer array's start is its element's."""
    by_type = {t: i for i, (t, _) in enumerate(structs)}
    t, fields = structs[sidx]
    base_at += offset - offset % max(tlen[t], 1)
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
                return _field_span(
                    offset - at, by_type[ft], types, tlen, structs, ps, prefix + base + ".", base_at + at
                )
            start = base_at + at + ((offset - at) // ps * ps if pointer else 0)
            return prefix + base, pointer, start
        at += size
    return prefix + "<padding>", False, base_at + offset


def _locate(address, starts, ends):
    """(block index, offset in its data) of the saved memory holding ``address``; None if the file
    does not hold it (runtime memory Blender does not write)."""
    i = int(np.searchsorted(starts, address, side="right")) - 1
    if i >= 0 and address < max(ends[i], starts[i] + 1):
        return i, address - starts[i]
    return None


def unexplained_differences(path_a, path_b):
    """Where two saves differ in ways that relocation does not explain.

    Both files must have the same blocks in the same order (code, length, struct, count; else
    every block is reported). A block header's address differing is relocation; so is a pointer
    field whose two values point into the same saved block at the same offset. What is left is
    keyed (block code, struct, field, kind) with kind 'runtime pointer' (neither value points at
    saved data, e.g. the window manager's timers, null in one save and set in the next; or both
    are set and one points at memory its file does not hold), 'pointer' (a link to saved data
    made, cleared or pointed elsewhere) or 'value' (any non-pointer byte).
    """
    a = open(path_a, "rb").read()
    b = open(path_b, "rb").read()
    ps, blocks_a = _blocks(a)
    ps_b, blocks_b = _blocks(b)
    if ps != ps_b or [k[0:1] + k[3:] for k in blocks_a] != [k[0:1] + k[3:] for k in blocks_b]:
        return {("*", "blocks", "layout", "value"): max(len(a), len(b))}
    fmt = "<Q" if ps == 8 else "<I"
    types, tlen, structs = _sdna(a, blocks_a)

    def saved(buf, blocks):
        addr = np.array([struct.unpack(fmt, buf[k[1] + 8 : k[1] + 8 + ps])[0] for k in blocks], np.uint64)
        order = np.argsort(addr, kind="stable")
        lens = np.array([k[3] for k in blocks], np.uint64)
        return addr[order], addr[order] + lens[order], order

    sa, ea, oa = saved(a, blocks_a)
    sb, eb, ob = saved(b, blocks_b)

    def where(v, s, e, o):
        hit = _locate(v, s, e) if v else None
        return None if hit is None else (int(o[hit[0]]), int(hit[1]))

    diff = np.nonzero(np.frombuffer(a, np.uint8) != np.frombuffer(b, np.uint8))[0]
    starts = np.array([blk[1] for blk in blocks_a])
    out: dict = {}
    for i in diff:
        code, start, dstart, ln, sdna, _ = blocks_a[int(np.searchsorted(starts, i, side="right")) - 1]
        if i < dstart:
            if 8 <= i - start < 8 + ps:
                continue  # the block was written at another address
            key = (code.rstrip(b"\0").decode(errors="replace"), "header", f"byte {i - start}", "value")
        else:
            name, ptr, at = _field_span(i - dstart, sdna, types, tlen, structs, ps)
            kind = "value"
            if ptr:
                p = dstart + at
                va = struct.unpack(fmt, a[p : p + ps])[0]
                vb = struct.unpack(fmt, b[p : p + ps])[0]
                wa, wb = where(va, sa, ea, oa), where(vb, sb, eb, ob)
                if wa is not None and wa == wb:
                    continue  # it moved with what it points at
                # neither at saved data (null or runtime memory), or one at memory its file does
                # not hold and the other where the allocator had happened to put a block that its
                # save wrote from a temporary copy: runtime memory, not data
                runtime = (wa is None and wb is None) or (va and vb and None in (wa, wb))
                kind = "runtime pointer" if runtime else "pointer"
            key = (code.rstrip(b"\0").decode(errors="replace"), types[structs[sdna][0]], name, kind)
        out[key] = out.get(key, 0) + 1
    return out
