"""Parametric test meshes with analytic curvature truth.

Every builder samples a parametric map X(u, v) on a grid, triangulates it and returns a
:class:`SurfaceMesh` whose ``H``, ``K`` and ``normals`` come from the first and second fundamental
forms of X, never from the mesh. The derivatives X_u, X_v, X_uu, X_uv, X_vv are computed exactly
(to rounding) by a small second-order forward-mode automatic differentiation (:class:`Jet`), so
the truth is analytic-grade (about 1e-15 relative), and the same machinery serves any new surface:
write X with the functions of this module (``sin``, ``cos``, ``log``, ...) and call
:func:`differential_geometry`.

Conventions (DESIGN.md section 2): H = (k1 + k2) / 2, K = k1 k2, and H > 0 for a sphere whose
normals point out. The analytic normal of every vertex agrees with the winding of the triangles
around it (the right-hand rule), and closed meshes are wound so that their normals point out
(positive signed volume). Grid resolution ``(nu, nv)`` counts quads (segments), not vertices.
Periodic directions (sphere longitude, both torus directions, the tube direction of cylinder and
catenoid) share their seam vertices, so those meshes are closed in that direction; sphere and
ellipsoid poles are single vertices with a triangle fan (the UV-sphere "needle" fans).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .baselines import boundary_vertex_mask

__all__ = [
    "Jet",
    "SurfaceMesh",
    "differential_geometry",
    "curvature_from_derivatives",
    "grid_mesh",
    "topological_boundary",
    "signed_volume",
    "sphere",
    "icosphere",
    "plane",
    "cylinder",
    "torus",
    "ellipsoid",
    "saddle",
    "monkey_saddle",
    "catenoid",
    "dini",
    "sin",
    "cos",
    "tan",
    "exp",
    "log",
    "sqrt",
    "sinh",
    "cosh",
]


# --------------------------------------------------------------------------------------------
# Second-order forward-mode differentiation in two variables (u, v)
# --------------------------------------------------------------------------------------------


class Jet:
    """A value with its exact gradient and Hessian with respect to (u, v).

    ``f`` is the value, ``gu, gv`` the first derivatives and ``huu, huv, hvv`` the second ones;
    each is a float or an array, broadcast as numpy does. Arithmetic with plain numbers and arrays
    works; unary functions go through :func:`Jet.chain`.
    """

    __slots__ = ("f", "gu", "gv", "huu", "huv", "hvv")
    __array_priority__ = 1000  # ndarray op Jet defers to Jet's reflected operators

    def __init__(self, f, gu=0.0, gv=0.0, huu=0.0, huv=0.0, hvv=0.0):
        self.f, self.gu, self.gv = f, gu, gv
        self.huu, self.huv, self.hvv = huu, huv, hvv

    @staticmethod
    def lift(x) -> Jet:
        return x if isinstance(x, Jet) else Jet(x)

    def chain(self, f0, d1, d2) -> Jet:
        """g(self) for a scalar function g with g = f0, g' = d1, g'' = d2 at ``self.f``."""
        return Jet(
            f0,
            d1 * self.gu,
            d1 * self.gv,
            d1 * self.huu + d2 * self.gu * self.gu,
            d1 * self.huv + d2 * self.gu * self.gv,
            d1 * self.hvv + d2 * self.gv * self.gv,
        )

    def __add__(self, o):
        o = Jet.lift(o)
        return Jet(
            self.f + o.f,
            self.gu + o.gu,
            self.gv + o.gv,
            self.huu + o.huu,
            self.huv + o.huv,
            self.hvv + o.hvv,
        )

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.f, -self.gu, -self.gv, -self.huu, -self.huv, -self.hvv)

    def __sub__(self, o):
        return self + (-Jet.lift(o))

    def __rsub__(self, o):
        return Jet.lift(o) + (-self)

    def __mul__(self, o):
        o = Jet.lift(o)
        a, b = self, o
        return Jet(
            a.f * b.f,
            a.gu * b.f + a.f * b.gu,
            a.gv * b.f + a.f * b.gv,
            a.huu * b.f + 2.0 * a.gu * b.gu + a.f * b.huu,
            a.huv * b.f + a.gu * b.gv + a.gv * b.gu + a.f * b.huv,
            a.hvv * b.f + 2.0 * a.gv * b.gv + a.f * b.hvv,
        )

    __rmul__ = __mul__

    def reciprocal(self) -> Jet:
        r = 1.0 / self.f
        return self.chain(r, -r * r, 2.0 * r * r * r)

    def __truediv__(self, o):
        if isinstance(o, Jet):
            return self * o.reciprocal()
        return self * (1.0 / o)

    def __rtruediv__(self, o):
        return Jet.lift(o) * self.reciprocal()

    def __pow__(self, p):
        if isinstance(p, Jet):
            raise TypeError("Jet ** Jet is not supported; use exp(p * log(x))")
        if p == 2:
            return self * self
        x = self.f
        return self.chain(x**p, p * x ** (p - 1), p * (p - 1) * x ** (p - 2))


def _unary(npf, d1f, d2f):
    def f(x):
        if isinstance(x, Jet):
            return x.chain(npf(x.f), d1f(x.f), d2f(x.f))
        return npf(x)

    f.__name__ = npf.__name__
    f.__doc__ = f"{npf.__name__} for floats, arrays and :class:`Jet` values."
    return f


sin = _unary(np.sin, np.cos, lambda x: -np.sin(x))
cos = _unary(np.cos, lambda x: -np.sin(x), lambda x: -np.cos(x))
tan = _unary(np.tan, lambda x: 1.0 / np.cos(x) ** 2, lambda x: 2.0 * np.tan(x) / np.cos(x) ** 2)
exp = _unary(np.exp, np.exp, np.exp)
log = _unary(np.log, lambda x: 1.0 / x, lambda x: -1.0 / (x * x))
sqrt = _unary(np.sqrt, lambda x: 0.5 / np.sqrt(x), lambda x: -0.25 / (x * np.sqrt(x)))
sinh = _unary(np.sinh, np.cosh, np.sinh)
cosh = _unary(np.cosh, np.sinh, np.cosh)


# --------------------------------------------------------------------------------------------
# Fundamental forms
# --------------------------------------------------------------------------------------------


def curvature_from_derivatives(Xu, Xv, Xuu, Xuv, Xvv, orientation: int = 1):
    """Unit normals, H and K from the analytic derivatives of X (arrays of shape (..., 3)).

    The normal is ``orientation * (X_u x X_v) / |X_u x X_v|``; with L = X_uu . n, M = X_uv . n,
    N = X_vv . n and E, F, G the first fundamental form,
    K = (LN - M^2) / (EG - F^2) and H = -(EN - 2FM + GL) / (2 (EG - F^2)); the minus sign gives
    H > 0 where the surface bends away from its normal (a sphere with outward normals).
    Returns ``(normals, H, K)``.
    """
    Xu, Xv, Xuu, Xuv, Xvv = (np.asarray(a, dtype=np.float64) for a in (Xu, Xv, Xuu, Xuv, Xvv))
    n = np.cross(Xu, Xv)
    n = orientation * n / np.linalg.norm(n, axis=-1, keepdims=True)
    E = np.einsum("...i,...i", Xu, Xu)
    F = np.einsum("...i,...i", Xu, Xv)
    G = np.einsum("...i,...i", Xv, Xv)
    L = np.einsum("...i,...i", Xuu, n)
    M = np.einsum("...i,...i", Xuv, n)
    N = np.einsum("...i,...i", Xvv, n)
    det = E * G - F * F
    K = (L * N - M * M) / det
    H = -(E * N - 2.0 * F * M + G * L) / (2.0 * det)
    return n, H, K


def _evaluate(X: Callable, u, v):
    """Position and derivatives of X at parameters (u, v), via :class:`Jet`."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u, v = np.broadcast_arrays(u, v)
    comps = [Jet.lift(c) for c in X(Jet(u, 1.0, 0.0), Jet(v, 0.0, 1.0))]
    if len(comps) != 3:
        raise ValueError("X(u, v) must return three components")

    def stack(attr):
        return np.stack(
            [np.broadcast_to(np.asarray(getattr(c, attr), np.float64), u.shape) for c in comps], -1
        )

    return tuple(stack(a) for a in ("f", "gu", "gv", "huu", "huv", "hvv"))


def differential_geometry(X: Callable, u, v, orientation: int = 1):
    """Analytic ``(points, normals, H, K)`` of the parametric surface X at (u, v).

    ``X(u, v)`` returns three components built from the arguments with ordinary arithmetic and
    this module's ``sin``/``cos``/``log``/... (so it can be differentiated exactly by :class:`Jet`).
    """
    P, Xu, Xv, Xuu, Xuv, Xvv = _evaluate(X, u, v)
    n, H, K = curvature_from_derivatives(Xu, Xv, Xuu, Xuv, Xvv, orientation)
    return P, n, H, K


# --------------------------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------------------------


@dataclass
class SurfaceMesh:
    """A triangulated test surface with its analytic truth per vertex."""

    name: str
    vertices: np.ndarray  #: (n, 3) float64
    faces: np.ndarray  #: (m, 3) int64, wound so the right-hand normal is ``normals``
    uv: np.ndarray  #: (n, 2) normalised parameters in [0, 1]
    H: np.ndarray  #: (n,) mean curvature, (k1 + k2) / 2, signed by ``normals``
    K: np.ndarray  #: (n,) Gaussian curvature
    normals: np.ndarray  #: (n, 3) analytic unit normals
    boundary: np.ndarray  #: (n,) bool, vertex on the mesh border
    params: dict = field(default_factory=dict)

    @property
    def principal_curvatures(self):
        """(k1, k2) with k1 <= k2, from H and K (the discriminant clamped at 0 for umbilics)."""
        d = np.sqrt(np.maximum(self.H**2 - self.K, 0.0))
        return self.H - d, self.H + d


def topological_boundary(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Mask of vertices on an edge that only one face uses (exact edge count)."""
    return boundary_vertex_mask(faces, n_vertices, exact=True)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed enclosed volume (positive for a closed mesh whose right-hand normals point out)."""
    p = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    return float(np.einsum("ij,ij->", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0)


def _grid_faces(iu: int, jv: int, nu: int, nv: int, periodic_u: bool) -> np.ndarray:
    """Two triangles per quad of an index grid with ``iu`` columns; rows are v.

    Triangles (i,j)-(i+1,j)-(i+1,j+1) and (i,j)-(i+1,j+1)-(i,j+1): their right-hand normal is
    along X_u x X_v.
    """
    i = np.arange(nu)
    j = np.arange(nv)
    I, J = np.meshgrid(i, j, indexing="xy")
    i1 = (I + 1) % iu if periodic_u else I + 1
    j1 = (J + 1) % jv
    p00 = J * iu + I
    p10 = J * iu + i1
    p11 = j1 * iu + i1
    p01 = j1 * iu + I
    t1 = np.stack([p00, p10, p11], -1).reshape(-1, 3)
    t2 = np.stack([p00, p11, p01], -1).reshape(-1, 3)
    return np.concatenate([t1, t2]).astype(np.int64)


def grid_mesh(
    name: str,
    X: Callable,
    u_range: tuple[float, float],
    v_range: tuple[float, float],
    nu: int,
    nv: int,
    *,
    periodic_u: bool = False,
    periodic_v: bool = False,
    orientation: int = 1,
    poles: tuple[Callable, Callable] | None = None,
    params: dict | None = None,
) -> SurfaceMesh:
    """Sample X on an (nu x nv)-quad grid and triangulate it, with analytic truth.

    ``orientation`` = +1 keeps the normal X_u x X_v, -1 flips normals and winding together.
    ``poles``: v_range's ends are single points (a sphere-like chart); the grid then keeps only
    the inner rings, each end becomes one vertex with a triangle fan, and its truth comes from
    the given graph charts ``(X_start, X_end)``, evaluated at (0, 0) with their own X_s x X_t
    normals flipped where needed to agree with the surface orientation. ``periodic_*`` welds the
    seam (the last column is the first one).
    """
    if nu < 1 or nv < 1:
        raise ValueError("nu and nv must be >= 1")
    if poles is not None and (not periodic_u or nv < 2 or nu < 3):
        raise ValueError("poles need a periodic u direction, nu >= 3 and nv >= 2")
    if periodic_u and nu < 3 or periodic_v and nv < 3:
        raise ValueError("a periodic direction needs at least 3 segments")
    u0, u1 = u_range
    v0, v1 = v_range
    iu = nu if periodic_u else nu + 1
    s = np.arange(iu) / nu
    if poles is None:
        jv = nv if periodic_v else nv + 1
        t = np.arange(jv) / nv
    else:
        jv = nv - 1  # inner rings only
        t = np.arange(1, nv) / nv
    S, T = np.meshgrid(s, t, indexing="xy")
    u = u0 + (u1 - u0) * S
    v = v0 + (v1 - v0) * T
    P, n, H, K = differential_geometry(X, u.ravel(), v.ravel(), orientation)
    uv = np.stack([S.ravel(), T.ravel()], -1)
    boundary = np.zeros(P.shape[0], dtype=bool)
    if not periodic_u:
        boundary |= (uv[:, 0] == 0.0) | (uv[:, 0] == 1.0)
    if not periodic_v and poles is None:
        boundary |= (uv[:, 1] == 0.0) | (uv[:, 1] == 1.0)

    if poles is None:
        faces = _grid_faces(iu, jv, nu, nv if periodic_v else nv, periodic_u)
    else:
        faces = _grid_faces(iu, jv, nu, nv - 2, periodic_u) if nv > 2 else np.zeros((0, 3), np.int64)
        ps = P.shape[0]
        pe = ps + 1
        i = np.arange(nu)
        i1 = (i + 1) % iu
        last = (jv - 1) * iu
        # Same winding rule as the grid: quad (pole, pole, ring[i+1], ring[i]) at the start and
        # (ring[i], ring[i+1], pole, pole) at the end, degenerate halves dropped.
        fan_s = np.stack([np.full(nu, ps), i1, i], -1)
        fan_e = np.stack([last + i, last + i1, np.full(nu, pe)], -1)
        faces = np.concatenate([faces, fan_s, fan_e]).astype(np.int64)
        extra_P, extra_n, extra_H, extra_K = [], [], [], []
        eps = 1e-6 * (v1 - v0)
        for chart, vv in zip(poles, (v0 + eps, v1 - eps), strict=True):
            Pp, npole, Hp, Kp = differential_geometry(chart, 0.0, 0.0, 1)
            # Orient the chart's normal like the surface's normal near the pole: the first ring.
            _, nr, _, _ = differential_geometry(X, np.array([u0]), np.array([vv]), orientation)
            if np.dot(npole, nr[0]) < 0:
                npole, Hp = -npole, -Hp
            extra_P.append(Pp)
            extra_n.append(npole)
            extra_H.append(Hp)
            extra_K.append(Kp)
        P = np.concatenate([P, np.array(extra_P)])
        n = np.concatenate([n, np.array(extra_n)])
        H = np.concatenate([H, np.array(extra_H)])
        K = np.concatenate([K, np.array(extra_K)])
        uv = np.concatenate([uv, [[0.5, 0.0], [0.5, 1.0]]])
        boundary = np.concatenate([boundary, [False, False]])
    if orientation < 0:
        faces = faces[:, [0, 2, 1]]
    return SurfaceMesh(
        name=name,
        vertices=np.ascontiguousarray(P),
        faces=np.ascontiguousarray(faces),
        uv=uv,
        H=H,
        K=K,
        normals=n,
        boundary=boundary,
        params=dict(params or {}, nu=nu, nv=nv),
    )


# --------------------------------------------------------------------------------------------
# The surfaces
# --------------------------------------------------------------------------------------------


def _ellipsoid_pole_charts(a: float, b: float, c: float):
    def top(s, t):
        return s, t, c * sqrt(1.0 - s * s / (a * a) - t * t / (b * b))

    def bottom(s, t):
        return s, t, -c * sqrt(1.0 - s * s / (a * a) - t * t / (b * b))

    return top, bottom


def ellipsoid(nu: int = 64, nv: int = 32, a: float = 1.0, b: float = 0.75, c: float = 0.5) -> SurfaceMesh:
    """Ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 as a UV grid (u longitude, v colatitude)."""

    def X(u, v):
        return a * cos(u) * sin(v), b * sin(u) * sin(v), c * cos(v)

    return grid_mesh(
        "ellipsoid",
        X,
        (0.0, 2 * np.pi),
        (0.0, np.pi),
        nu,
        nv,
        periodic_u=True,
        orientation=-1,
        poles=_ellipsoid_pole_charts(a, b, c),
        params=dict(a=a, b=b, c=c),
    )


def sphere(nu: int = 64, nv: int = 32, R: float = 1.0) -> SurfaceMesh:
    """UV sphere of radius R: nu segments of longitude, nv of colatitude, single-vertex poles."""
    m = ellipsoid(nu, nv, R, R, R)
    m.name = "sphere"
    m.params = dict(R=R, nu=nu, nv=nv)
    return m


def icosphere(subdiv: int = 3, R: float = 1.0) -> SurfaceMesh:
    """Subdivided icosahedron projected on the sphere of radius R (20 * 4**subdiv faces)."""
    phi = (1.0 + 5.0**0.5) / 2.0
    V = np.array(
        [
            [-1, phi, 0],
            [1, phi, 0],
            [-1, -phi, 0],
            [1, -phi, 0],
            [0, -1, phi],
            [0, 1, phi],
            [0, -1, -phi],
            [0, 1, -phi],
            [phi, 0, -1],
            [phi, 0, 1],
            [-phi, 0, -1],
            [-phi, 0, 1],
        ],
        dtype=np.float64,
    )
    F = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ],
        dtype=np.int64,
    )
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(subdiv):
        e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        key = np.sort(e, axis=1)
        uniq, inv = np.unique(key[:, 0] * len(V) + key[:, 1], return_inverse=True)
        a, b = uniq // len(V), uniq % len(V)
        mid = V[a] + V[b]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = len(F)
        ids = inv.reshape(3, m) + len(V)  # ab, bc, ca
        ab, bc, ca = ids
        V = np.concatenate([V, mid])
        F = np.concatenate(
            [
                np.stack([F[:, 0], ab, ca], -1),
                np.stack([F[:, 1], bc, ab], -1),
                np.stack([F[:, 2], ca, bc], -1),
                np.stack([ab, bc, ca], -1),
            ]
        )
    n = V.copy()
    P = R * V
    nvert = len(V)
    uv = np.stack(
        [
            (np.arctan2(V[:, 1], V[:, 0]) % (2 * np.pi)) / (2 * np.pi),
            np.arccos(np.clip(V[:, 2], -1.0, 1.0)) / np.pi,
        ],
        -1,
    )
    return SurfaceMesh(
        name="icosphere",
        vertices=P,
        faces=F.astype(np.int64),
        uv=uv,
        H=np.full(nvert, 1.0 / R),
        K=np.full(nvert, 1.0 / R**2),
        normals=n,
        boundary=np.zeros(nvert, dtype=bool),
        params=dict(subdiv=subdiv, R=R),
    )


def plane(nu: int = 16, nv: int = 16, size: float = 2.0) -> SurfaceMesh:
    """Square [-size/2, size/2]^2 in the plane z = 0, normal +z; H = K = 0 exactly."""
    h = size / 2.0

    def X(u, v):
        return u, v, 0.0 * u

    return grid_mesh("plane", X, (-h, h), (-h, h), nu, nv, params=dict(size=size))


def cylinder(nu: int = 64, nv: int = 16, R: float = 1.0, height: float = 2.0) -> SurfaceMesh:
    """Open tube of radius R around z (welded seam), outward normals: H = 1/(2R), K = 0."""

    def X(u, v):
        return R * cos(u), R * sin(u), v + 0.0 * u

    return grid_mesh(
        "cylinder",
        X,
        (0.0, 2 * np.pi),
        (-height / 2, height / 2),
        nu,
        nv,
        periodic_u=True,
        params=dict(R=R, height=height),
    )


def torus(nu: int = 64, nv: int = 32, R: float = 1.0, r: float = 0.4) -> SurfaceMesh:
    """Torus with tube radius r around a circle of radius R (closed, both seams welded).

    Outward normals: K = cos v / (r (R + r cos v)) changes sign between the outer and inner
    equator; H = (R + 2 r cos v) / (2 r (R + r cos v)).
    """

    def X(u, v):
        w = R + r * cos(v)
        return w * cos(u), w * sin(u), r * sin(v)

    return grid_mesh(
        "torus",
        X,
        (0.0, 2 * np.pi),
        (0.0, 2 * np.pi),
        nu,
        nv,
        periodic_u=True,
        periodic_v=True,
        params=dict(R=R, r=r),
    )


def saddle(nu: int = 32, nv: int = 32, c: float = 1.0, size: float = 2.0) -> SurfaceMesh:
    """Hyperbolic paraboloid z = (x^2 - y^2) / (2c) over a square; K = -1/c^2 at the origin."""
    h = size / 2.0

    def X(u, v):
        return u + 0.0 * v, v + 0.0 * u, (u * u - v * v) / (2.0 * c)

    return grid_mesh("saddle", X, (-h, h), (-h, h), nu, nv, params=dict(c=c, size=size))


def monkey_saddle(nu: int = 32, nv: int = 32, c: float = 1.0, size: float = 2.0) -> SurfaceMesh:
    """Monkey saddle z = (x^3 - 3 x y^2) / c^2 over a square (flat umbilic at the origin)."""
    h = size / 2.0

    def X(u, v):
        return u + 0.0 * v, v + 0.0 * u, (u * u * u - 3.0 * u * v * v) / (c * c)

    return grid_mesh("monkey_saddle", X, (-h, h), (-h, h), nu, nv, params=dict(c=c, size=size))


def catenoid(nu: int = 64, nv: int = 32, c: float = 1.0, half_height: float = 1.0) -> SurfaceMesh:
    """Catenoid r = c cosh(z/c) (welded seam, open ends), normals away from the axis.

    Minimal surface: H = 0, K = -1 / (c^2 cosh^4(z/c)).
    """

    def X(u, v):
        w = c * cosh(v / c)
        return w * cos(u), w * sin(u), v + 0.0 * u

    return grid_mesh(
        "catenoid",
        X,
        (0.0, 2 * np.pi),
        (-half_height, half_height),
        nu,
        nv,
        periodic_u=True,
        params=dict(c=c, half_height=half_height),
    )


def dini(
    nu: int = 32,
    nv: int = 32,
    a: float = 1.0,
    b: float = 0.2,
    u_range: tuple[float, float] = (0.0, 4 * np.pi),
    v_range: tuple[float, float] = (0.2, 1.5),
) -> SurfaceMesh:
    """Dini's surface of the paper's eq. 14 (a = 1, b = 0.2, u in [0, 4 pi], v in [0.2, 1.5]).

    x = a cos u sin v, y = a sin u sin v, z = a (cos v + ln tan(v/2)) + b u. Open patch; its
    Gaussian curvature is the constant -1 / (a^2 + b^2) (a pseudospherical surface), its mean
    curvature varies fast near the rim v -> 0. The paper's coarse mesh is ``dini(32, 32)``.
    Normal: X_u x X_v.
    """

    def X(u, v):
        return a * cos(u) * sin(v), a * sin(u) * sin(v), a * (cos(v) + log(tan(v / 2.0))) + b * u

    return grid_mesh("dini", X, u_range, v_range, nu, nv, params=dict(a=a, b=b))
