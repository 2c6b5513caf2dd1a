"""Test and bench helper: `radiosity.Solver` shooting from square blocks of map vertices.

The product (``core/indirect.py``) gives the solver its own patches and factor
columns.  The solver's tests and ``bench/bench_radiosity.py`` use the simpler set-up
here: patches of ``patch_texels x patch_texels`` map vertices of one face (at most
``max_patches`` of them: the block is enlarged, the same for all faces), each
shooting as the rectangle its vertices' cells cover in the face plane (cell of vertex
(i, j): ``[(i-1/2) h, (i+1/2) h] x [(j-1/2) h, (j+1/2) h]``, h the face's texel), and
``hemicube=True``: factors from Cohen & Greenberg's hemicube at every receiver
(``hemicube_res``, exact cell factors), cast by rays against the patches themselves
(:func:`patch_hemicube_rows`; a ``tracer`` is not used), all computed at the first shot.
"""
import numpy as np

from shadow_maps.core import packed_keys, radiosity, visibility
from shadow_maps.core.hemicube import receiver_rows
from shadow_maps.core.occlusion import polygon_factors

__all__ = ["box_receivers", "patch_keys", "block_patches", "patch_hemicube_rows",
           "BlockSolver", "solve"]


def box_receivers(n, albedo=0.5, radiance0=None, faces=range(6)):
    """Unit cube [0,1]^3, inward normals, n x n cell-centred map vertices a wall.

    Wall k = 2 a + s lies on x_a = s (a = axis, s = 0/1); u, v = the next
    axes.  ``faces`` selects the walls present (drop one for an open box).
    """
    P, Nn, fa, ij, org, U, V = [], [], [], [], [], [], []
    h = 1.0 / n
    I, J = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    I, J = I.ravel(), J.ravel()
    for k, f in enumerate(faces):
        a, s = divmod(f, 2)
        e = np.eye(3)
        u, v, w = e[(a + 1) % 3], e[(a + 2) % 3], e[a]
        o = s * w + 0.5 * h * (u + v)
        P.append(o + h * (I[:, None] * u + J[:, None] * v))
        Nn.append(np.tile(w * (1.0 if s == 0 else -1.0), (n * n, 1)))
        fa.append(np.full(n * n, k))
        ij.append(np.stack([I, J], 1))
        org.append(o); U.append(u); V.append(v)
    P = np.concatenate(P)
    N = len(P)
    if radiance0 is None:
        radiance0 = np.ones((N, 3))
    return radiosity.Receivers(points=P, normals=np.concatenate(Nn), albedo=albedo,
                               area=h * h, face=np.concatenate(fa),
                               ij=np.concatenate(ij), face_origin=np.array(org),
                               face_u=np.array(U), face_v=np.array(V),
                               face_texel=h, radiance0=radiance0)


def patch_keys(rc, p):
    """One int64 per receiver, ordered by (face, i // p, j // p)."""
    return packed_keys.pack(rc.face, rc.ij[:, 0] // p, rc.ij[:, 1] // p)


def block_patches(rc, key):
    """``(patch_of (N,), polygons (M,4,3), area (M,))`` of the patches named by one
    ``key`` per receiver (:func:`patch_keys`: ``p x p`` blocks)."""
    uniq, inv = np.unique(key, return_inverse=True)
    inv = inv.reshape(-1)
    M = len(uniq)
    big = np.iinfo(np.int64).max
    imin = np.full(M, big); jmin = np.full(M, big)
    imax = np.full(M, -big); jmax = np.full(M, -big)
    np.minimum.at(imin, inv, rc.ij[:, 0]); np.maximum.at(imax, inv, rc.ij[:, 0])
    np.minimum.at(jmin, inv, rc.ij[:, 1]); np.maximum.at(jmax, inv, rc.ij[:, 1])
    poly, area = radiosity.patch_rectangles(rc, packed_keys.unpack(uniq)[0], imin - 0.5,
                                            imax + 0.5, jmin - 0.5, jmax + 0.5, inv)
    return inv, poly, area


def patch_hemicube_rows(points, normals, polygons, res=64, two_sided=False):
    """(N, M) hemicube factors from receivers to (M,K,3) patch polygons, the
    patches being the only geometry (:func:`.hemicube.receiver_rows`): they hide
    each other, and a patch seen from its back hides what is behind it and
    receives nothing (unless ``two_sided``)."""
    poly = np.asarray(polygons, np.float64)
    M, K = poly.shape[:2]
    tris = np.concatenate([np.stack([poly[:, 0], poly[:, k], poly[:, k + 1]], 1)
                           for k in range(1, K - 1)])              # fans, (M*(K-2),3,3)
    owner = np.tile(np.arange(M), K - 2)
    area2 = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    keep = area2 > 1e-12 * max(float(area2.max()), 1e-300)
    tris, owner = tris[keep], owner[keep]
    normal = np.cross(poly, np.roll(poly, -1, axis=1)).sum(axis=1)     # Newell
    tracer = visibility.build(tris)

    def items(origins, dirs, t, tri):
        m = owner[tri]
        if two_sided:
            return m
        return np.where(np.einsum("ij,ij->i", normal[m], dirs) < 0, m, -1)

    return receiver_rows(points, normals, tracer, items, M, res,
                         offset=visibility.CAST_REL * tracer.scale)


def polygon_columns(rc, polygons, tracer=None, two_sided=False, counts=(16, 64, 0.01)):
    """A `radiosity.Solver` ``columns`` hook: occluded factors from the receivers
    ``rc`` to the patch polygons (`occlusion.polygon_factors`; the direct light's
    path, patches as polygon emitters)."""
    def columns(ms):
        return list(polygon_factors(rc.points, rc.normals, list(np.asarray(polygons)[ms]),
                                    tracer, two_sided=two_sided, counts=counts).T)
    return columns


class BlockSolver(radiosity.Solver):
    """`radiosity.Solver` on ``patch_texels`` blocks (see the module docstring);
    other keywords go to the solver."""

    def __init__(self, receivers, tracer=None, patch_texels=8, max_patches=None,
                 hemicube=False, hemicube_res=64, two_sided=False, min_samples=16,
                 max_samples=64, columns=None, **kw):
        rc = (receivers if isinstance(receivers, radiosity.Receivers)
              else radiosity.Receivers(**receivers))
        p = max(1, int(patch_texels))
        if max_patches is not None and len(rc):
            # smallest block (>= patch_texels) giving at most max_patches
            p = max(p, int(np.sqrt(len(rc) / max(1, int(max_patches)))))
            while len(np.unique(patch_keys(rc, p))) > max_patches and p < 1 << 30:
                p += 1
        patches = block_patches(rc, patch_keys(rc, p))
        if columns is None:
            columns = polygon_columns(rc, patches[1], tracer, two_sided,
                                      (min_samples, max_samples, 0.01))
        super().__init__(rc, patches=patches, columns=columns, **kw)
        self.patch_texels = p
        self.two_sided = bool(two_sided)
        if hemicube:
            self.columns = self._hemicube_columns
            self._hemicube = None
            self.hemicube_res = int(hemicube_res)

    def _hemicube_columns(self, ms):
        if self._hemicube is None:
            self._hemicube = patch_hemicube_rows(self.rc.points, self.rc.normals,
                                                 self.polygons, self.hemicube_res,
                                                 self.two_sided)
            self.set_matrix(np.asfortranarray(self._hemicube))
        return [self._hemicube[:, m] for m in ms]


def solve(receivers, tracer=None, **kw):
    """Run :class:`BlockSolver` to the end; returns a `radiosity.Solution`."""
    return BlockSolver(receivers, tracer, **kw).run()
