"""A procedural atrium: the architectural scene of the scale bench and tests.

Pure numpy (no Blender): :func:`atrium` returns the parts as polygon meshes and
the lights as plain records; ``build_samples.build_atrium`` turns them into a
Blender scene. A two-storey court, 24 x 16 m and 10 m high (metres, z up):

* outer walls 0.4 m thick with round-arched windows (curved soffits),
* two arcades of seven turned columns (base mouldings, shaft, capital) and
  round arches between them, carrying galleries at 6 m,
* balustrades of turned balusters along the galleries (many small curved
  faces), a roof with a wide opening over the court,
* a fountain (torus basin, bowl, sphere), benches and spheres on pedestals,
* lit by a sun through the roof opening, a rectangular area light under one
  gallery and a point light under the other.

``detail`` scales the number of segments of every curved part (1: about 80,000
triangles in about 60 objects). Winding: every part's polygons face outwards
(counter-clockwise seen from outside), as Blender meshes do.
"""
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Part", "Light", "Scene", "atrium", "CAMERA"]

#: A view across the court from its south-west corner: (location, target).
CAMERA = ((-7.0, -3.3, 1.7), (4.0, 4.5, 2.2))

COLORS = {
    "plaster": (0.75, 0.72, 0.66), "stone": (0.52, 0.47, 0.40), "marble": (0.80, 0.79, 0.76),
    "terracotta": (0.62, 0.33, 0.20), "wood": (0.36, 0.23, 0.13), "slate": (0.30, 0.33, 0.36),
    "bronze": (0.45, 0.36, 0.20), "teal": (0.15, 0.42, 0.40),
}


@dataclass
class Part:
    """One object: polygons in world space.

    Attributes
    ----------
    name : str
    points : (P, 3) float64
    offsets : (M + 1,) int64
        CSR offsets of the polygons into ``indices``.
    indices : (L,) int64
    color : str
        Key into :data:`COLORS`.
    smooth : bool
        Shade smooth (curved parts).
    """
    name: str
    points: np.ndarray
    offsets: np.ndarray
    indices: np.ndarray
    color: str
    smooth: bool = False

    @property
    def n_triangles(self):
        return int((np.diff(self.offsets) - 2).sum())


@dataclass
class Light:
    """A Blender light: ``kind`` in POINT, SUN, AREA; ``props`` set on the light data."""
    name: str
    kind: str
    location: tuple
    rotation: tuple = (0.0, 0.0, 0.0)
    props: dict = field(default_factory=dict)


@dataclass
class Scene:
    parts: list
    lights: list

    @property
    def n_triangles(self):
        return sum(p.n_triangles for p in self.parts)


# ------------------------------------------------------------------ meshes ---
class _Mesh:
    """Accumulates polygons (lists of points) with their own vertices."""

    def __init__(self):
        self.points, self.sizes, self.indices, self.n = [], [], [], 0

    def add_grid(self, grid, closed_u=False, closed_v=False):
        """Quads of a (nv, nu, 3) grid of points; ``closed_u`` / ``closed_v`` wrap
        a direction. Counter-clockwise seen from the side of (d/du x d/dv)."""
        g = np.asarray(grid, np.float64)
        nv, nu = g.shape[:2]
        idx = self.n + np.arange(nv * nu).reshape(nv, nu)
        self.points.append(g.reshape(-1, 3))
        self.n += nv * nu
        r = np.arange(nv if closed_v else nv - 1)[:, None]
        c = np.arange(nu if closed_u else nu - 1)[None, :]
        r1, c1 = (r + 1) % nv, (c + 1) % nu
        quads = np.stack(np.broadcast_arrays(idx[r, c], idx[r, c1], idx[r1, c1], idx[r1, c]),
                         axis=-1).reshape(-1, 4)
        self.add_indices(quads)

    def add_point(self, point):
        """Add one vertex; returns its index."""
        self.points.append(np.asarray(point, np.float64).reshape(1, 3))
        self.n += 1
        return self.n - 1

    def add_indices(self, polys):
        """Polygons (k, n) of vertices already added."""
        polys = np.asarray(polys, np.int64)
        self.indices.append(polys.ravel())
        self.sizes.append(np.full(len(polys), polys.shape[1]))

    def add_polygon(self, pts):
        p = np.asarray(pts, np.float64).reshape(-1, 3)
        self.points.append(p)
        self.indices.append(self.n + np.arange(len(p)))
        self.sizes.append(np.array([len(p)]))
        self.n += len(p)

    def add_box(self, lo, hi):
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        for q in ([(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)],   # bottom
                  [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],   # top
                  [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],   # -y
                  [(x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0)],   # +y
                  [(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)],   # -x
                  [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)]):  # +x
            self.add_polygon(q)

    def part(self, name, color, smooth=False):
        """The polygons as a :class:`Part`, coincident vertices welded."""
        offsets = np.concatenate([[0], np.cumsum(np.concatenate(self.sizes))]).astype(np.int64)
        points, inverse = np.unique(np.round(np.concatenate(self.points), 9), axis=0,
                                    return_inverse=True)
        indices = inverse.reshape(-1)[np.concatenate(self.indices)]
        return Part(name, points, offsets, indices.astype(np.int64), color, smooth)


def _lathe(mesh, centre, profile, segments, closed=False):
    """Surface of revolution about the vertical axis through ``centre``: ``profile``
    (k, 2) of (radius, height), bottom to top (normals outwards). Ends of radius 0
    are poles (triangle fans), other ends are closed by a disk; ``closed``: the
    profile is a loop (a torus)."""
    r, z = np.asarray(profile, np.float64).T
    c = np.asarray(centre, np.float64)
    pole0, pole1 = (not closed) and r[0] == 0, (not closed) and r[-1] == 0
    rows = slice(1 if pole0 else 0, len(r) - 1 if pole1 else len(r))
    rr, zz = r[rows], z[rows]
    phi = 2 * np.pi * np.arange(segments) / segments
    grid = np.stack([c[0] + rr[:, None] * np.cos(phi)[None],
                     c[1] + rr[:, None] * np.sin(phi)[None],
                     np.broadcast_to(c[2] + zz[:, None], (len(rr), segments))], axis=-1)
    base = mesh.n
    mesh.add_grid(grid, closed_u=True, closed_v=closed)
    ring = base + np.arange(len(rr) * segments).reshape(len(rr), segments)
    nxt = np.roll(np.arange(segments), -1)
    for pole, row, flip in ((pole0, 0, True), (pole1, -1, False)):
        if closed:
            break
        if pole:
            p = np.full(segments, mesh.add_point(c + (0.0, 0.0, z[0] if flip else z[-1])))
            tris = (np.stack([p, ring[row][nxt], ring[row]], 1) if flip
                    else np.stack([ring[row], ring[row][nxt], p], 1))
            mesh.add_indices(tris)
        else:
            mesh.add_indices((ring[row][::-1] if flip else ring[row])[None])


def _sphere(mesh, centre, radius, segments):
    rings = max(4, segments // 2)
    th = np.linspace(0.0, np.pi, rings + 1)
    profile = np.stack([radius * np.sin(th), -radius * np.cos(th)], 1)
    profile[0, 0] = profile[-1, 0] = 0.0
    _lathe(mesh, centre, profile, segments)


def _torus(mesh, centre, major, minor, segments):
    k = max(8, segments // 2)
    a = 2 * np.pi * np.arange(k) / k
    profile = np.stack([major - minor * np.cos(a), -minor * np.sin(a)], 1)
    _lathe(mesh, centre, profile, segments, closed=True)


def _arch(mesh, x0, x1, spring, y0, y1, top, segments, soffit=True):
    """A round arch between x0 and x1 springing at height ``spring``, through the
    wall slab y0..y1: the spandrel faces up to ``top`` on both sides and the soffit."""
    cx, r = 0.5 * (x0 + x1), 0.5 * (x1 - x0)
    a = np.linspace(np.pi, 0.0, segments + 1)
    ax, az = cx + r * np.cos(a), spring + r * np.sin(a)
    for y, flip in ((y0, False), (y1, True)):          # front (-y) and back (+y)
        arc = np.stack([ax, np.full_like(ax, y), az], 1)
        up = np.stack([ax, np.full_like(ax, y), np.full_like(az, top)], 1)
        grid = np.stack([arc, up])                      # (2, n, 3): rows arc -> top
        mesh.add_grid(grid if not flip else grid[:, ::-1])
    if soffit:
        front = np.stack([ax, np.full_like(ax, y0), az], 1)
        back = np.stack([ax, np.full_like(ax, y1), az], 1)
        mesh.add_grid(np.stack([back, front]))


def _rotate_xy(part, angle, about=(0.0, 0.0)):
    c, s = math.cos(angle), math.sin(angle)
    p = part.points.copy()
    x, y = p[:, 0] - about[0], p[:, 1] - about[1]
    p[:, 0], p[:, 1] = about[0] + c * x - s * y, about[1] + s * x + c * y
    part.points = p
    return part


# ------------------------------------------------------------------- parts ---
def _outer_wall(name, length, height, thick, windows, seg):
    """A wall along x (centred at 0) in the slab y in [0, thick], with ``windows``
    round-arched openings (width 1.6 m, sill 0.9 m, springing 2.6 m)."""
    m = _Mesh()
    x0, x1 = -0.5 * length, 0.5 * length
    w, sill, spring = 1.6, 0.9, 2.6
    lintel = spring + 0.5 * w + 0.4
    centres = np.linspace(x0, x1, windows + 2)[1:-1]
    edges = [x0] + [v for c in centres for v in (c - 0.5 * w, c + 0.5 * w)] + [x1]
    for a, b in zip(edges[0::2], edges[1::2]):          # piers, full height to the lintel
        m.add_box((a, 0.0, 0.0), (b, thick, lintel))
    for c in centres:
        m.add_box((c - 0.5 * w, 0.0, 0.0), (c + 0.5 * w, thick, sill))   # below the sill
        _arch(m, c - 0.5 * w, c + 0.5 * w, spring, 0.0, thick, lintel, seg)
    m.add_box((x0, 0.0, lintel), (x1, thick, height))   # upper wall
    return m.part(name, "plaster")


def _column(name, x, y, height, seg, z0=0.0):
    m = _Mesh()
    m.add_box((x - 0.36, y - 0.36, z0), (x + 0.36, y + 0.36, z0 + 0.25))      # plinth
    r = 0.24
    shaft = [(r * (1.0 - 0.12 * (t ** 2)), 0.55 + t * (height - 1.25))
             for t in np.linspace(0.0, 1.0, 8)]
    profile = ([(0.32, 0.25), (0.33, 0.29), (0.33, 0.33), (0.31, 0.37), (0.285, 0.40),
                (0.27, 0.45), (0.28, 0.49), (0.27, 0.52), (r, 0.55)] + shaft[1:]
               + [(0.23, height - 0.66), (0.25, height - 0.62), (0.24, height - 0.58),
                  (0.26, height - 0.48), (0.30, height - 0.38), (0.34, height - 0.30),
                  (0.36, height - 0.25)])
    _lathe(m, (x, y, z0), profile, seg)
    m.add_box((x - 0.42, y - 0.42, z0 + height - 0.25), (x + 0.42, y + 0.42, z0 + height))
    return m.part(name, "marble", smooth=True)


def _arcade(name, xs, y, spring, top, thick, seg):
    """Round arches between consecutive column axes ``xs`` (piers are the columns)."""
    m = _Mesh()
    for a, b in zip(xs[:-1], xs[1:]):
        _arch(m, a + 0.42, b - 0.42, spring, y - 0.5 * thick, y + 0.5 * thick, top, seg)
    for a in xs:                                        # the wall over each column
        m.add_box((a - 0.42, y - 0.5 * thick, spring), (a + 0.42, y + 0.5 * thick, top))
    return m.part(name, "plaster")


def _balustrade(name, x0, x1, y, z, n, seg):
    m = _Mesh()
    profile = [(0.05, 0.0), (0.07, 0.04), (0.06, 0.08), (0.04, 0.16), (0.075, 0.34),
               (0.085, 0.44), (0.06, 0.56), (0.035, 0.66), (0.05, 0.72), (0.065, 0.78)]
    for x in np.linspace(x0 + 0.2, x1 - 0.2, n):
        _lathe(m, (x, y, z), profile, seg)
    m.add_box((x0, y - 0.09, z + 0.78), (x1, y + 0.09, z + 0.9))            # handrail
    m.add_box((x0, y - 0.1, z - 0.08), (x1, y + 0.1, z))                     # base rail
    return m.part(name, "stone", smooth=True)


def atrium(detail=1.0):
    """The atrium (module doc): a :class:`Scene` of :class:`Part` and :class:`Light`."""
    seg = max(8, int(round(48 * detail)))
    small = max(6, int(round(16 * detail)))
    arch_seg = max(6, int(round(24 * detail)))
    parts = []
    L, W, H, T = 24.0, 16.0, 10.0, 0.4

    m = _Mesh()
    m.add_box((-0.5 * L - T, -0.5 * W - T, -0.3), (0.5 * L + T, 0.5 * W + T, 0.0))
    parts.append(m.part("Floor", "stone"))
    m = _Mesh()                                          # a raised pavement round the court
    m.add_box((-8.0, -4.0, 0.0), (8.0, -3.6, 0.12))
    m.add_box((-8.0, 3.6, 0.0), (8.0, 4.0, 0.12))
    parts.append(m.part("Kerb", "slate"))

    # outer walls: long walls along x at y = -W/2 - T .. -W/2 and W/2 .. W/2 + T
    for k, (yy, rot) in enumerate(((-0.5 * W - T, 0.0), (0.5 * W, 0.0))):
        p = _outer_wall(f"Wall long {k}", L + 2 * T, H, T, 6, arch_seg)
        p.points = p.points + [0.0, yy, 0.0]
        parts.append(p)
    for k, xx in enumerate((-0.5 * L - T, 0.5 * L)):
        p = _outer_wall(f"Wall short {k}", W, H, T, 3, arch_seg)
        p = _rotate_xy(p, 0.5 * math.pi)                 # along y, slab x in [-T, 0]
        p.points = p.points + [xx + T, 0.0, 0.0]
        parts.append(p)

    # arcades at y = +-4.5, columns every 3 m
    xs = np.arange(-9.0, 9.01, 3.0)
    col_h, spring, gallery = 4.2, 4.2, 6.0
    for row, y in enumerate((-4.5, 4.5)):
        for c, x in enumerate(xs):
            parts.append(_column(f"Column {row}.{c}", x, y, col_h, seg))
        parts.append(_arcade(f"Arcade {row}", xs, y, spring, gallery, 0.5, arch_seg))
        # gallery slab from the arcade to the outer wall
        m = _Mesh()
        s = 1 if y > 0 else -1
        ya, yb = sorted((y - s * 0.25, s * 0.5 * W))
        m.add_box((-0.5 * L, ya, gallery), (0.5 * L, yb, gallery + 0.3))
        parts.append(m.part(f"Gallery {row}", "plaster"))
        parts.append(_balustrade(f"Balustrade {row}", xs[0] - 0.42, xs[-1] + 0.42,
                                 y, gallery + 0.38, 56, small))
    # upper columns on the galleries carrying the roof
    for row, y in enumerate((-4.5, 4.5)):
        for c, x in enumerate(xs[::2]):
            parts.append(_column(f"Upper column {row}.{c}", x, y + (0.6 if y > 0 else -0.6),
                                 H - gallery - 0.3, seg, z0=gallery + 0.3))
    # roof: a frame round the opening over the court
    m = _Mesh()
    m.add_box((-0.5 * L - T, -0.5 * W - T, H), (0.5 * L + T, -4.0, H + 0.4))
    m.add_box((-0.5 * L - T, 4.0, H), (0.5 * L + T, 0.5 * W + T, H + 0.4))
    m.add_box((-0.5 * L - T, -4.0, H), (-8.0, 4.0, H + 0.4))
    m.add_box((8.0, -4.0, H), (0.5 * L + T, 4.0, H + 0.4))
    parts.append(m.part("Roof", "terracotta"))

    # fountain
    m = _Mesh()
    _lathe(m, (0.0, 0.0, 0.0), [(1.6, 0.0), (1.6, 0.45), (1.45, 0.45), (1.45, 0.2),
                                (0.0, 0.2)], seg)
    parts.append(m.part("Fountain basin", "stone", smooth=True))
    m = _Mesh()
    _torus(m, (0.0, 0.0, 0.45), 1.525, 0.1, seg)
    parts.append(m.part("Fountain rim", "marble", smooth=True))
    m = _Mesh()
    _lathe(m, (0.0, 0.0, 0.2), [(0.18, 0.0), (0.12, 0.5), (0.1, 0.9), (0.5, 1.1), (0.6, 1.25),
                                (0.0, 1.25)], seg)
    _sphere(m, (0.0, 0.0, 1.55), 0.3, seg)
    parts.append(m.part("Fountain bowl", "bronze", smooth=True))
    # benches and spheres on pedestals round the court
    for k, (x, y) in enumerate(((-5.0, -2.5), (5.0, -2.5), (-5.0, 2.5), (5.0, 2.5))):
        m = _Mesh()
        m.add_box((x - 1.0, y - 0.25, 0.4), (x + 1.0, y + 0.25, 0.48))
        for dx in (-0.8, 0.8):
            m.add_box((x + dx - 0.08, y - 0.2, 0.0), (x + dx + 0.08, y + 0.2, 0.4))
        parts.append(m.part(f"Bench {k}", "wood"))
    for k, (x, y) in enumerate(((-7.0, 0.0), (7.0, 0.0), (-10.5, -6.5), (10.5, 6.5))):
        m = _Mesh()
        m.add_box((x - 0.3, y - 0.3, 0.0), (x + 0.3, y + 0.3, 1.0))
        parts.append(m.part(f"Pedestal {k}", "slate"))
        m = _Mesh()
        _sphere(m, (x, y, 1.35), 0.35, seg)
        parts.append(m.part(f"Sphere {k}", "teal", smooth=True))

    lights = [
        Light("Sun", "SUN", (0.0, 0.0, 20.0),
              (math.radians(20.0), 0.0, math.radians(20.0)),
              dict(energy=4.0, angle=math.radians(1.5))),
        Light("Gallery panel", "AREA", (0.0, 6.6, gallery - 0.02), (0.0, 0.0, 0.0),
              dict(shape='RECTANGLE', size=2.0, size_y=0.6, energy=400.0)),
        Light("Lamp", "POINT", (-6.0, -6.5, 3.2), (0.0, 0.0, 0.0),
              dict(energy=600.0, shadow_soft_size=0.1)),
    ]
    return Scene(parts, lights)
