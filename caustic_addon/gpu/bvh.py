"""A bounding-volume hierarchy of the glass for the shaders: built in numpy, packed in float textures.

The GPU passes find every surface a ray meets by traversing this tree in GLSL
(``glsl/bvh.glsl``), on both hosts (float RGBA textures read with ``texelFetch``).

Build: a linear BVH. The triangles are sorted once by the 63-bit Morton code of their centroids;
then, one level of the tree at a time and vectorised over every node of the level (no per-node
Python), each node splits its range at the highest bit in which its first and last codes differ
(a spatial median; at the median index below depth 30 or where the codes are equal), down to
leaves of at most ``leaf_size`` triangles; boxes are reduced bottom-up. Measured on the bunny
(69k triangles) against a binned surface-area-heuristic build written the same way: 0.24 s
against 0.68 s of CPU to build, 41.5 against 34.7 nodes visited per refracted ray (llvmpipe)
-- the heuristic's saving does not pay for its build in a bake.

Layout (everything float32, integers below 2^24 are exact):

* node texture, ``NODE_ROW`` nodes per row, 4 texels per node, each node holding its two
  children's boxes (a traversal tests both boxes where it reads the parent):
  ``(c0 min, c0 ref) (c0 max, c0 count) (c1 min, c1 ref) (c1 max, c1 count)``, where a child with
  count 0 is an inner node at index ``ref`` and a child with count k > 0 a leaf of faces
  ``ref .. ref + k - 1``. The root is node 0. A tree of one leaf has a root whose second child
  is empty (count 0, ref -1).
* faces are reordered so that every leaf is a contiguous range; ``order[k]`` is the original
  index of face ``k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BVH", "build_bvh", "NODE_ROW"]

NODE_ROW = 1024  #: nodes per row of the node texture (4 texels each)
#: Morton splits down to this depth, then medians (a bounded depth on duplicate codes)
MORTON_DEPTH = 30
#: the shader's traversal stack holds this many nodes (bvh.glsl BVH_STACK); deeper trees are refused
BVH_STACK_LIMIT = 40


@dataclass
class BVH:
    order: np.ndarray  #: (m,) original face index of each reordered face
    child_lo: np.ndarray  #: (n, 2, 3) children's box minima
    child_hi: np.ndarray  #: (n, 2, 3) children's box maxima
    child_ref: np.ndarray  #: (n, 2) inner node index, or first face of a leaf (-1: empty)
    child_count: np.ndarray  #: (n, 2) 0 for an inner node, else the leaf's face count
    depth: int  #: levels below the root

    @property
    def n_nodes(self) -> int:
        return self.child_ref.shape[0]

    def node_texture(self, pad: float = 0.0) -> np.ndarray:
        """(rows, 4 * NODE_ROW, 4) float32; boxes grown by ``pad`` on every side and rounded
        outward to float32, so that a float32 slab test never misses a triangle a ray touches.
        An empty child gets an inverted box (never hit)."""
        n = self.n_nodes
        rows = -(-n // NODE_ROW)
        t = np.zeros((rows * NODE_ROW, 4, 4), np.float64)
        empty = self.child_ref < 0
        lo = np.where(empty[..., None], 1e30, self.child_lo - pad)
        hi = np.where(empty[..., None], -1e30, self.child_hi + pad)
        lo32 = lo.astype(np.float32)
        hi32 = hi.astype(np.float32)
        lo32 = np.where(lo32 > lo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
        hi32 = np.where(hi32 < hi, np.nextafter(hi32, np.float32(np.inf)), hi32)
        for c in range(2):
            t[:n, 2 * c, :3] = lo32[:, c]
            t[:n, 2 * c, 3] = self.child_ref[:, c]
            t[:n, 2 * c + 1, :3] = hi32[:, c]
            t[:n, 2 * c + 1, 3] = self.child_count[:, c]
        return t.reshape(rows, 4 * NODE_ROW, 4).astype(np.float32)


def _spread(x):
    """21-bit integers with two zero bits between their bits (uint64)."""
    x = x.astype(np.uint64) & np.uint64(0x1FFFFF)
    x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
    return x


def morton(cen):
    lo, hi = cen.min(0), cen.max(0)
    q = ((cen - lo) / np.where(hi > lo, hi - lo, 1) * (2**21 - 1)).astype(np.int64)
    return _spread(q[:, 0]) | (_spread(q[:, 1]) << np.uint64(1)) | (_spread(q[:, 2]) << np.uint64(2))


def split_points(codes, s, e):
    """first index in [s, e) of the upper half of the highest differing bit; median if equal codes"""
    a = codes[s]
    b = codes[e - 1]
    x = a ^ b
    # highest set bit
    hb = np.floor(np.log2(np.maximum(x, 1).astype(np.float64))).astype(np.int64)
    # exactness of log2 on uint64 up to 2^63: float64 log2 may round near powers of two; fix up
    hb = np.where((np.uint64(1) << hb.astype(np.uint64)) > x, hb - 1, hb)
    hb = np.where((np.uint64(1) << (hb + 1).astype(np.uint64)) <= x, hb + 1, hb)
    prefix = ((a >> hb.astype(np.uint64)) | np.uint64(1)) << hb.astype(np.uint64)
    # first index in [s, e) whose code is >= prefix (codes are sorted within each segment only)
    lo, hi = s.copy(), e.copy()
    for _ in range(int(np.max(e - s)).bit_length() + 1):
        mid = (lo + hi) // 2
        below = codes[np.minimum(mid, codes.size - 1)] < prefix
        open_ = lo < hi
        lo = np.where(below & open_, mid + 1, lo)
        hi = np.where(~below & open_, mid, hi)
    sp = lo
    sp = np.where(x == 0, (s + e) // 2, sp)
    return np.clip(sp, s + 1, e - 1)


def build_bvh(vertices, faces, leaf_size: int = 4) -> BVH:
    """Linear BVH over triangles ``faces`` of ``vertices`` (see the module docstring)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    m = f.shape[0]
    if m == 0:
        raise ValueError("a BVH needs at least one triangle")
    p = v[f]
    tlo, thi = p.min(axis=1), p.max(axis=1)
    codes = morton(0.5 * (tlo + thi))
    order = np.argsort(codes, kind="stable")
    codes = codes[order]
    tlo, thi = tlo[order], thi[order]
    # top-down: split every segment [start, start + count) of the sorted triangles; node ids are
    # given level by level, so a node's children always have larger ids than the node
    levels = []  # per level: (start, count, parent, slot, node id or -1 for a leaf)
    start, count = np.array([0]), np.array([m])
    parent, slot = np.array([-1]), np.array([0])
    n_nodes = 0
    depth = 0
    while start.size:
        leaf = (count <= leaf_size) & (parent >= 0)
        node_id = np.full(start.size, -1)
        node_id[~leaf] = n_nodes + np.arange(int((~leaf).sum()))
        n_nodes += int((~leaf).sum())
        levels.append((start, count, parent, slot, node_id))
        inner = ~leaf
        if not inner.any():
            break
        ist, icn, nid = start[inner], count[inner], node_id[inner]
        if m <= leaf_size:
            half = icn  # one leaf under the root, an empty second child
        elif depth < MORTON_DEPTH:
            half = split_points(codes, ist, ist + icn) - ist
        else:
            half = icn // 2
        two = half < icn
        start = np.concatenate([ist, (ist + half)[two]])
        count = np.concatenate([half, (icn - half)[two]])
        parent = np.concatenate([nid, nid[two]])
        slot = np.concatenate([np.zeros(ist.size, np.int64), np.ones(int(two.sum()), np.int64)])
        depth += 1
    if depth >= BVH_STACK_LIMIT:
        raise RuntimeError(f"BVH of depth {depth}: the shader's stack holds {BVH_STACK_LIMIT}")
    cl = np.zeros((n_nodes, 2, 3))
    ch = np.zeros((n_nodes, 2, 3))
    cr = np.full((n_nodes, 2), -1, np.int64)
    cc = np.zeros((n_nodes, 2), np.int64)
    # bottom-up: a leaf's box from its triangles, an inner node's from its two children
    for start, count, parent, slot, node_id in reversed(levels):
        leaf = node_id < 0
        lo = np.zeros((start.size, 3))
        hi = np.zeros((start.size, 3))
        if leaf.any():
            s_, c_ = start[leaf], count[leaf]
            srt = np.argsort(s_)
            at = np.stack([s_[srt], s_[srt] + c_[srt]], 1).reshape(-1)
            lo_l = np.minimum.reduceat(np.concatenate([tlo, tlo[:1]]), at, axis=0)[0::2]
            hi_l = np.maximum.reduceat(np.concatenate([thi, thi[:1]]), at, axis=0)[0::2]
            inv = np.empty_like(srt)
            inv[srt] = np.arange(srt.size)
            lo[leaf], hi[leaf] = lo_l[inv], hi_l[inv]
        nid = node_id[~leaf]
        one = cr[nid, 1] < 0  # a node with an empty second child
        lo[~leaf] = np.where(one[:, None], cl[nid, 0], np.minimum(cl[nid, 0], cl[nid, 1]))
        hi[~leaf] = np.where(one[:, None], ch[nid, 0], np.maximum(ch[nid, 0], ch[nid, 1]))
        has = parent >= 0
        pp, ss = parent[has], slot[has]
        cl[pp, ss] = lo[has]
        ch[pp, ss] = hi[has]
        cr[pp, ss] = np.where(leaf[has], start[has], node_id[has])
        cc[pp, ss] = np.where(leaf[has], count[has], 0)
    return BVH(order, cl, ch, cr, cc, depth)


FACE_ROW = 2048  #: faces per row of the face texture (6 texels each)
#: faces per leaf: measured on llvmpipe (CPU time of the bunny's 512^2 grid trace) 1.73 s at 1,
#: 1.38 at 2, 1.26 at 4, 1.17 at 8, 1.21 at 16 (the ball: 0.89 at 8, 1.03 at 16)
LEAF_SIZE = 8


@dataclass
class GlassTextures:
    """The glass as the shaders read it: faces in BVH order and the tree (see bvh.glsl)."""

    faces: np.ndarray  #: (rows, 6 * FACE_ROW, 4) float32
    nodes: np.ndarray  #: (rows, 4 * NODE_ROW, 4) float32
    bvh: BVH
    n_faces: int

    @property
    def order(self) -> np.ndarray:
        return self.bvh.order

    def defines(self) -> tuple:
        return (("FACE_ROW", str(FACE_ROW)), ("NODE_ROW", str(NODE_ROW)))


def pack_glass(vertices, faces, normals, glass_of_face, patch, leaf_size: int = LEAF_SIZE) -> GlassTextures:
    """Build the BVH of a (merged) glass mesh and pack faces and nodes into float textures.

    Per face (texels): ``p0, glass id``, ``p1, patch id``, ``p2, original face index``, then the
    three vertex normals. The tree's boxes are grown by 1e-6 of the glass's size.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n = np.asarray(normals, np.float64)
    m = f.shape[0]
    if m >= 1 << 24:
        raise ValueError(f"{m} faces: the GPU passes index at most 2^24 faces")
    bvh = build_bvh(v, f, leaf_size)
    o = bvh.order
    rows = -(-m // FACE_ROW)
    ft = np.zeros((rows * FACE_ROW, 6, 4))
    ft[:m, :3, :3] = v[f[o]]
    ft[:m, 0, 3] = np.asarray(glass_of_face)[o]
    ft[:m, 1, 3] = np.asarray(patch)[o]
    ft[:m, 2, 3] = o
    ft[:m, 3:, :3] = n[f[o]]
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
    return GlassTextures(
        faces=ft.reshape(rows, 6 * FACE_ROW, 4).astype(np.float32),
        nodes=bvh.node_texture(pad=1e-6 * size),
        bvh=bvh,
        n_faces=m,
    )
