"""Small mesh readers for the benchmark: ASCII OBJ, ASCII and binary PLY, optionally gzip'ed.

Only positions and faces are read; polygons are fan-triangulated. Nothing is cleaned: unreferenced
vertices, duplicated or non-manifold faces stay as the file has them, since the estimators must
cope with exactly that.
"""

from __future__ import annotations

import gzip
import io
from pathlib import Path

import numpy as np

__all__ = ["load_mesh", "read_obj", "read_ply"]

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def _open_bytes(path) -> bytes:
    path = Path(path)
    data = path.read_bytes()
    if path.suffix == ".gz" or data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    return data


def _fan(polys: list[list[int]]) -> np.ndarray:
    tris = [(p[0], p[k], p[k + 1]) for p in polys for k in range(1, len(p) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def read_obj(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Positions and triangles of an ASCII OBJ (``v`` and ``f`` records, 1-based or negative)."""
    verts: list[str] = []
    polys: list[list[int]] = []
    for line in io.StringIO(data.decode("utf-8", errors="replace")):
        if line.startswith("v "):
            verts.append(line[2:])
        elif line.startswith("f "):
            polys.append([int(tok.split("/", 1)[0]) for tok in line[2:].split()])
    V = np.array(" ".join(verts).split(), dtype=np.float64).reshape(-1, 3) if verts else np.zeros((0, 3))
    # "v x y z [w]" would break the reshape; OBJ writers in practice give three numbers
    n = len(V)
    resolved = [[i - 1 if i > 0 else n + i for i in p] for p in polys]
    return V, _fan(resolved)


def _ply_header(data: bytes):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError("not a PLY file")
    body = data.index(b"\n", end) + 1
    fmt = None
    elements = []  # (name, count, [(prop name, dtype) or (prop name, (count dtype, item dtype))])
    for raw in data[:end].decode("ascii", errors="replace").splitlines():
        tok = raw.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elements.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property":
            if tok[1] == "list":
                elements[-1][2].append((tok[4], (_PLY_TYPES[tok[2]], _PLY_TYPES[tok[3]])))
            else:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
    return fmt, elements, body


def read_ply(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Positions and triangles of a PLY file (ascii, binary_little_endian, binary_big_endian)."""
    fmt, elements, pos = _ply_header(data)
    V = np.zeros((0, 3))
    F = np.zeros((0, 3), np.int64)
    if fmt == "ascii":
        lines = data[pos:].decode("ascii", errors="replace").splitlines()
        at = 0
        for name, count, props in elements:
            block = lines[at : at + count]
            at += count
            if name == "vertex":
                cols = [p[0] for p in props]
                arr = np.array(" ".join(block).split(), dtype=np.float64).reshape(count, len(cols))
                V = arr[:, [cols.index(c) for c in "xyz"]]
            elif name == "face":
                if len(props) == 1:
                    flat = np.array(" ".join(block).split(), dtype=np.int64)
                    if flat.size == 4 * count and np.all(flat[::4] == 3):
                        F = flat.reshape(count, 4)[:, 1:]
                        continue
                polys = []
                for ln in block:
                    t = ln.split()
                    k = int(t[0])
                    polys.append([int(x) for x in t[1 : 1 + k]])
                F = _fan(polys)
        return V, F
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise ValueError(f"unsupported PLY format {fmt!r}")
    end = "<" if fmt == "binary_little_endian" else ">"
    for name, count, props in elements:
        if all(not isinstance(t, tuple) for _, t in props):
            dt = np.dtype([(p, end + t) for p, t in props])
            arr = np.frombuffer(data, dtype=dt, count=count, offset=pos)
            pos += dt.itemsize * count
            if name == "vertex":
                V = np.stack([arr[c].astype(np.float64) for c in "xyz"], -1)
            continue
        # An element with a list: fast path when every list has three entries and is the only
        # list (faces of a triangle mesh), else a plain loop.
        lists = [i for i, (_, t) in enumerate(props) if isinstance(t, tuple)]
        fields = []
        for p, t in props:
            if isinstance(t, tuple):
                fields += [(p + "_n", end + t[0]), (p, end + t[1], (3,))]
            else:
                fields.append((p, end + t))
        dt = np.dtype(fields)
        ok = len(lists) == 1 and pos + dt.itemsize * count <= len(data)
        if ok:
            arr = np.frombuffer(data, dtype=dt, count=count, offset=pos)
            lname = props[lists[0]][0]
            ok = bool(np.all(arr[lname + "_n"] == 3))
        if ok:
            pos += dt.itemsize * count
            if name == "face":
                F = arr[lname].astype(np.int64)
            continue
        polys = []
        for _ in range(count):
            row = []
            for _p, t in props:
                if isinstance(t, tuple):
                    cdt, idt = np.dtype(end + t[0]), np.dtype(end + t[1])
                    k = int(np.frombuffer(data, cdt, 1, pos)[0])
                    pos += cdt.itemsize
                    row = np.frombuffer(data, idt, k, pos).astype(np.int64).tolist()
                    pos += idt.itemsize * k
                else:
                    pos += np.dtype(t).itemsize
            polys.append(row)
        if name == "face":
            F = _fan(polys)
    return V, F


def load_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n,3) float64, faces (m,3) int64)`` from an .obj or .ply file (or .gz of one)."""
    path = Path(path)
    data = _open_bytes(path)
    stem = path.name[:-3] if path.name.endswith(".gz") else path.name
    if stem.lower().endswith(".obj"):
        return read_obj(data)
    if stem.lower().endswith(".ply") or data.startswith(b"ply"):
        return read_ply(data)
    raise ValueError(f"{path}: unknown mesh format (want .obj or .ply)")
