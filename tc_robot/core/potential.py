"""V̄: the Euclidean shortest-path length (taut string) from S to every cell centre of a grid region.

The region is the union of the closed squares of the passable cells 4-connected to the source;
everything else (other cells, outside the array) is an obstacle whose interior paths may not enter.
A path may graze obstacle corners and run along their edges, but not slip between two obstacle
cells that touch only at a corner (a pinch).

Method (exact): shortest paths bend only at convex corners of the obstacle region, so for a cell
centre t, d(t) = min(|St| if S sees t, min over corners u that see t of d(u) + |ut|), the last bend
u being one where a taut path can continue into t (tangent to the obstacle at u, on the side of its
turn). Corners first, then cells, are settled in certified rounds of growing slack sigma: a target
t needs only the candidates u with d(u) + |ut| <= |St| + sigma (a lower bound |Su| + sigma' for a
corner not settled yet), and once one of them sees t no untested candidate can beat it; for the
corners, a Dijkstra over the visibility edges found so far, every edge of a path of excess at most
sigma having been tested. A corner's candidates {t : |St| - |ut| >= d(u) - sigma} form a thin cone
behind it, enumerated from targets binned by distance and direction from S (or, when fewer, the
converse ellipse per target). Visibility is decided per viewpoint for all its targets at once by an
angular sweep over the obstacles near them: between consecutive directions of obstacle corners
the first obstacle along the ray is one fixed rectangle, so each target is tested against that one,
exactly; targets exactly in line with a nearer corner (integer test) are tested against all. All
geometry is done in grid units, where corners are integers and centres half-integers, so every
visibility predicate compares exactly representable rationals: ties (grazing a corner) are exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tc_robot.core.geometry import Point

_FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
# Relative tolerance (grid units) for "strictly shorter" and ties.
_TOL = 1e-9
# Elements per vectorised chunk (memory bound).
_CHUNK = 1 << 18
# Pseudo-angle margin within which a target may be exactly in line with a corner (checked exactly).
_AMB = 1e-9
_TWO_PI = 2.0 * np.pi
# First slack (grid units) of the certified rounds, and its growth per round.
_SIGMA1, _GROW1 = 0.25, 4.0  # corners
_SIGMA2, _GROW2 = 1.0 / 32.0, 2.0  # cells
# Candidate pairs (sources x targets) few enough to test all at once.
_FEW = 1 << 14
# Rectangles of a viewpoint few enough to test each of its targets against all (no sweep).
_FEW_RECTS = 3
# Distance bins about S for the candidate cones.
_NBIN = 24


@dataclass
class GeodesicField:
    dist: np.ndarray  # float (cols, rows), metres, inf where not reachable
    parent: np.ndarray  # int (cols, rows): index into nodes of the last bend (-1 straight from S / none)
    nodes: np.ndarray  # (K, 2) convex corners (bend points), metres
    node_dist: np.ndarray  # (K,) geodesic distance of each node, metres (inf if unreached)


def reachable(passable: np.ndarray, source: tuple[int, int]) -> np.ndarray:
    """bool (cols, rows): passable cells 4-connected to source (diagonal touches do not connect)."""
    p = np.asarray(passable, dtype=bool)
    c, r = source
    if not (0 <= c < p.shape[0] and 0 <= r < p.shape[1]) or not p[c, r]:
        return np.zeros_like(p)
    lab, _ = ndimage.label(p, structure=_FOUR)
    return lab == lab[c, r]


def bfs_steps(passable: np.ndarray, source: tuple[int, int], cell_size: float = 1.0) -> np.ndarray:
    """4-connected step counts from source times cell_size (inf where unreachable)."""
    p = np.asarray(passable, dtype=bool)
    cols, rows = p.shape
    out = np.full(p.shape, np.inf)
    if not reachable(p, source).any():
        return out
    ids = np.arange(cols * rows).reshape(cols, rows)
    src, dst = [], []
    for a, b in (
        ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
        ((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
    ):
        ok = p[a] & p[b]
        src.append(ids[a][ok])
        dst.append(ids[b][ok])
    s = np.concatenate(src)
    d = np.concatenate(dst)
    g = csr_matrix((np.ones(len(s)), (s, d)), shape=(cols * rows, cols * rows))
    dd = dijkstra(g, directed=False, indices=int(ids[source]), unweighted=True)
    return dd.reshape(cols, rows) * cell_size


# ---------------------------------------------------------------- small vector helpers
# (np.take and np.flatnonzero: much faster than fancy and boolean indexing on large arrays.)


def _wrap(a):
    """Angles to [-pi, pi)."""
    return (a + np.pi) % _TWO_PI - np.pi


def _ranges(starts, counts) -> tuple[np.ndarray, np.ndarray]:
    """(owner, index): for each i the indices starts[i] .. starts[i] + counts[i] - 1, flattened in
    order of i."""
    counts = np.asarray(counts, dtype=np.int64)
    owner = np.repeat(np.arange(len(counts)), counts)
    if len(owner) == 0:
        return owner, np.zeros(0, dtype=np.int64)
    shift = np.asarray(starts, dtype=np.int64) - (np.cumsum(counts) - counts)
    return owner, np.arange(len(owner), dtype=np.int64) + shift.take(owner)


def _runs(sorted_ids: np.ndarray) -> np.ndarray:
    """Start index of each run of equal values in a sorted array."""
    if len(sorted_ids) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.r_[True, sorted_ids[1:] != sorted_ids[:-1]])


def _run_chunks(counts: np.ndarray, limit: int):
    """Slices [i, j) of consecutive runs holding at most `limit` elements in all (or one run)."""
    end = np.cumsum(counts)
    i = 0
    while i < len(counts):
        j = max(int(np.searchsorted(end, end[i] - counts[i] + limit, side="right")), i + 1)
        yield i, j
        i = j


def _pick(mask: np.ndarray, *arrays: np.ndarray) -> list[np.ndarray]:
    """The elements of each array where mask holds."""
    i = np.flatnonzero(mask)
    return [a.take(i) for a in arrays]


def _pseudo(x, y):
    """Direction of (x, y) != 0 as a pseudo-angle in [0, 4), increasing counter-clockwise from
    (0, -1), a half turn apart for opposite vectors: exactly equal for exactly parallel vectors (one
    correctly rounded division)."""
    p = y / (np.abs(x) + np.abs(y))
    return np.where(x >= 0, p + 1.0, 3.0 - p)


def _unpseudo(q):
    """A direction vector with pseudo-angle q."""
    r = q <= 2.0
    p = np.where(r, q - 1.0, 3.0 - q)
    a = 1.0 - np.abs(p)
    return np.where(r, a, -a), p


def _slab(dx, dy, x0, x1, y0, y1):
    """Parameter interval (lo, hi) of (0,0) + t (dx, dy) inside the open rectangle, elementwise;
    empty when lo >= hi."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ax = x0 / dx
        bx = x1 / dx
        ay = y0 / dy
        by = y1 / dy
    zx = dx == 0
    zy = dy == 0
    inside_x = (x0 < 0) & (x1 > 0)
    inside_y = (y0 < 0) & (y1 > 0)
    lo_x = np.where(zx, np.where(inside_x, -np.inf, np.inf), np.minimum(ax, bx))
    hi_x = np.where(zx, np.where(inside_x, np.inf, -np.inf), np.maximum(ax, bx))
    lo_y = np.where(zy, np.where(inside_y, -np.inf, np.inf), np.minimum(ay, by))
    hi_y = np.where(zy, np.where(inside_y, np.inf, -np.inf), np.maximum(ay, by))
    return np.maximum(lo_x, lo_y), np.minimum(hi_x, hi_y)


def _meets(dx, dy, x0, x1, y0, y1) -> np.ndarray:
    """The closed segment (0,0)-(dx, dy) meets the open rectangle (x0, x1) x (y0, y1), elementwise.
    Separating axes: the two box axes and the segment's normal. Exact for the half-integer inputs
    used here (every product is a multiple of 1/4 far below 2**52)."""
    out = (np.minimum(dx, 0.0) < x1) & (np.maximum(dx, 0.0) > x0)
    out &= (np.minimum(dy, 0.0) < y1) & (np.maximum(dy, 0.0) > y0)
    a = dx * y0
    b = dx * y1
    c = dy * x0
    d = dy * x1
    c00, c10, c01, c11 = a - c, a - d, b - c, b - d
    hi = np.maximum(np.maximum(c00, c10), np.maximum(c01, c11))
    lo = np.minimum(np.minimum(c00, c10), np.minimum(c01, c11))
    return out & (hi > 0) & (lo < 0)


def _rects(blocked: np.ndarray) -> np.ndarray:
    """Disjoint rectangles (c0, r0, c1, r1) covering the True cells, cells c0 <= c < c1 and
    r0 <= r < r1: the runs of each column merged with identical runs of the next columns (as
    geometry.cells_to_rects)."""
    cols, rows = blocked.shape
    e = np.zeros((cols, rows + 2), dtype=np.int8)
    e[:, 1:-1] = blocked
    d = np.diff(e, axis=1)
    c, r0 = np.nonzero(d == 1)
    _, r1 = np.nonzero(d == -1)  # the same row-major order: run by run
    order = np.lexsort((c, r1, r0))
    c, r0, r1 = c[order], r0[order], r1[order]
    new = np.ones(len(c), dtype=bool)
    new[1:] = (r0[1:] != r0[:-1]) | (r1[1:] != r1[:-1]) | (c[1:] != c[:-1] + 1)
    st = np.flatnonzero(new)
    if len(st) == 0:
        return np.zeros((0, 4), dtype=np.int64)
    en = np.r_[st[1:], len(c)] - 1
    return np.stack([c[st], r0[st], c[en] + 1, r1[st]], axis=1)


# ---------------------------------------------------------------- the obstacle scene


class _Scene:
    """Obstacles of one region in grid units: open rectangles, pinch vertices, convex corners, and
    an index of the obstacles by their direction from S."""

    def __init__(self, blocked: np.ndarray, sx: float, sy: float) -> None:
        r = _rects(blocked).astype(float)
        self.x0, self.y0, self.x1, self.y1 = r[:, 0], r[:, 1], r[:, 2], r[:, 3]
        self.nr = len(self.x0)
        self.m = 4 * max(blocked.shape) + 5  # range of doubled relative coordinates
        self.sx, self.sy = sx, sy
        b = np.pad(blocked, 1, constant_values=True)
        sw, se, nw, ne = b[:-1, :-1], b[1:, :-1], b[:-1, 1:], b[1:, 1:]
        count = sw.astype(np.int8) + se + nw + ne
        pinch = (count == 2) & ((sw & ne) | (se & nw))
        pi, pj = np.nonzero(pinch)
        self.px = pi.astype(float)
        self.py = pj.astype(float)
        # Bend points: convex corners, one blocked cell of four. A pinch vertex is never one: any
        # taut bend there would pass from one free quadrant to the opposite one through the pinch.
        nodes, quads = [], []
        single = count == 1
        for quad, qx, qy in ((sw, -1, -1), (se, 1, -1), (nw, -1, 1), (ne, 1, 1)):
            ii, jj = np.nonzero(single & quad)
            nodes.append(np.stack([ii, jj], axis=1))
            quads.append(np.tile([qx, qy], (len(ii), 1)))
        self.nodes = np.concatenate(nodes).astype(float)
        self.quads = np.concatenate(quads).astype(float)
        # A vertex-to-vertex segment along a grid line between two blocked cells touches no open
        # rectangle (they are separate) yet runs inside the obstacle: prefix counts of such unit
        # edges, horizontal (hcum[i, j]: units x < i on line y = j) and vertical.
        hb = b[1:-1, :-1] & b[1:-1, 1:]  # (cols, rows + 1): unit edge [i, i+1] on line j
        vb = b[:-1, 1:-1] & b[1:, 1:-1]  # (cols + 1, rows): unit edge [j, j+1] on line i
        self.hcum = np.concatenate([np.zeros((1, hb.shape[1]), np.int64), np.cumsum(hb, axis=0)])
        self.vcum = np.concatenate([np.zeros((vb.shape[0], 1), np.int64), np.cumsum(vb, axis=1)], axis=1)
        self._index()

    def _index(self) -> None:
        """Items (rectangles, then pinches) with their angular span and distance range from S,
        registered in angular buckets."""
        sx, sy = self.sx, self.sy
        cx = np.stack([self.x0, self.x1, self.x1, self.x0], axis=1) - sx
        cy = np.stack([self.y0, self.y0, self.y1, self.y1], axis=1) - sy
        mid = np.arctan2(0.5 * (cy[:, 0] + cy[:, 2]), 0.5 * (cx[:, 0] + cx[:, 1]))
        rel = _wrap(np.arctan2(cy, cx) - mid[:, None])  # S is outside every rectangle: span < pi
        amin = np.concatenate([mid + rel.min(axis=1), np.arctan2(self.py - sy, self.px - sx)])
        amax = np.concatenate([mid + rel.max(axis=1), amin[self.nr :]])
        gx = np.maximum(np.maximum(self.x0 - sx, sx - self.x1), 0.0)
        gy = np.maximum(np.maximum(self.y0 - sy, sy - self.y1), 0.0)
        rp = np.hypot(self.px - sx, self.py - sy)
        self.rho0 = np.concatenate([np.hypot(gx, gy), rp]) - 1e-9
        self.rho1 = np.concatenate([np.hypot(cx, cy).max(axis=1), rp]) + 1e-9
        self.nbk = nb = 256 if len(amin) > 64 else 16
        self.bw = _TWO_PI / nb
        b0 = np.floor((amin - 1e-9 + np.pi) / self.bw).astype(np.int64)
        b1 = np.floor((amax + 1e-9 + np.pi) / self.bw).astype(np.int64)
        item, k = _ranges(b0, np.minimum(b1 - b0 + 1, nb))
        bucket = k % nb
        order = np.argsort(bucket, kind="stable")
        self.bitem = item.take(order)
        self.ib0 = b0 % nb
        self.bptr = np.concatenate([[0], np.cumsum(np.bincount(bucket, minlength=nb))])

    def incident(self, alo, ahi, rlo, rhi) -> tuple[np.ndarray, np.ndarray]:
        """CSR (ptr, items) per group: the items that may meet a segment whose points all lie at
        directions in [alo, ahi] (alo <= ahi, unwrapped) and distances in [rlo, rhi] from S."""
        nb = self.nbk
        b0 = np.floor((alo - 1e-9 + np.pi) / self.bw).astype(np.int64)
        b1 = np.floor((ahi + 1e-9 + np.pi) / self.bw).astype(np.int64)
        g, k = _ranges(b0, np.minimum(b1 - b0 + 1, nb))
        k %= nb
        g2, pos = _ranges(self.bptr.take(k), np.diff(self.bptr).take(k))
        g = g.take(g2)
        k = k.take(g2)
        it = self.bitem.take(pos)
        # An item spanning several queried buckets is kept in the first of them only (or twice if
        # both spans wrap round the circle: harmless).
        ok = (k == (b0 % nb).take(g)) | (k == self.ib0.take(it))
        ok &= (self.rho1.take(it) >= rlo.take(g)) & (self.rho0.take(it) <= rhi.take(g))
        g, it = _pick(ok, g, it)
        return np.concatenate([[0], np.cumsum(np.bincount(g, minlength=len(alo)))]), it

    def visible_pairs(self, s, vx, vy, dx, dy, c, r_t, th_t, lines: bool) -> np.ndarray:
        """Visibility of pairs sorted by source s (viewpoint (vx, vy)[s], target that plus (dx, dy),
        at distance r_t and direction th_t from S), where every target of source s satisfies
        |St| - |vt| >= c[s]: then every point x of its segments has |Sx| >= c[s], and lies at a
        direction from S between the viewpoint's and the target's. By batches of sources of
        bounded obstacle counts."""
        out = np.zeros(len(s), dtype=bool)
        if len(s) == 0:
            return out
        st = _runs(s)
        n = np.diff(np.r_[st, len(s)])
        us = s.take(st)
        gx, gy = vx.take(us), vy.take(us)
        thv = np.arctan2(gy - self.sy, gx - self.sx)
        dth = th_t - np.repeat(thv, n)
        dth = np.where(dth >= np.pi, dth - _TWO_PI, np.where(dth < -np.pi, dth + _TWO_PI, dth))
        alo = thv + np.minimum(np.minimum.reduceat(dth, st), 0.0)
        ahi = thv + np.maximum(np.maximum.reduceat(dth, st), 0.0)
        cu = c.take(us)
        rlo = np.maximum(cu - 1e-7 * (1.0 + np.abs(cu)), 0.0)  # (the pairs meet c within a tolerance)
        rhi = np.maximum(np.maximum.reduceat(r_t, st), np.hypot(gx - self.sx, gy - self.sy))
        for a, b in _run_chunks(self.incident_bound(alo, ahi) + n, _CHUNK):
            ptr, items = self.incident(alo[a:b], ahi[a:b], rlo[a:b], rhi[a:b])
            p0, p1 = st[a], st[b - 1] + n[b - 1]
            pg = np.repeat(np.arange(b - a), n[a:b])
            out[p0:p1] = self.visible(gx[a:b], gy[a:b], ptr, items, pg, dx[p0:p1], dy[p0:p1], lines)
        return out

    def incident_bound(self, alo, ahi) -> np.ndarray:
        """Bucket entries incident() will look at per group (an upper bound of its items)."""
        nb = self.nbk
        b0 = np.floor((alo - 1e-9 + np.pi) / self.bw).astype(np.int64)
        b1 = np.floor((ahi + 1e-9 + np.pi) / self.bw).astype(np.int64)
        cnt = np.minimum(b1 - b0 + 1, nb)
        total = int(self.bptr[-1])
        # Entries of buckets b0 .. b0 + cnt - 1 (mod nb): whole turns plus a cyclic interval.
        cum = np.concatenate([self.bptr, self.bptr[1:] + total])
        lo = b0 % nb
        return cum.take(lo + cnt) - cum.take(lo)

    def visible(self, vx, vy, ptr, items, pg, dx, dy, lines: bool) -> np.ndarray:
        """bool per pair: the segment from the viewpoint (vx, vy)[pg] to that plus (dx, dy) enters
        no obstacle interior and passes through no pinch vertex, given that only the items (CSR
        ptr, items) of group pg can meet it. `lines`: targets may be vertices in line with the
        viewpoint along a grid line. Targets never coincide with their viewpoint. The pairs of a
        group with few rectangles or targets are tested against each rectangle, the others by an
        angular sweep."""
        n = len(pg)
        blocked = np.zeros(n, dtype=bool)
        if n == 0:
            return ~blocked
        ng = len(vx)
        ig = np.repeat(np.arange(ng), np.diff(ptr))
        isr = items < self.nr
        rg, ri = _pick(isr, ig, items)
        pgp, pit = _pick(~isr, ig, items)
        pit -= self.nr
        rptr = np.concatenate([[0], np.cumsum(np.bincount(rg, minlength=ng))])
        vxr, vyr = vx.take(rg), vy.take(rg)
        x0, x1 = self.x0.take(ri) - vxr, self.x1.take(ri) - vxr
        y0, y1 = self.y0.take(ri) - vyr, self.y1.take(ri) - vyr
        boxes = (rptr, x0, x1, y0, y1)
        m = np.diff(rptr)
        if int(m.take(pg).sum()) <= 3 * n + 8192:
            brute_g = np.ones(ng, dtype=bool)
        else:
            # Per group, testing each pair against each rectangle when that is the cheaper.
            npg = np.bincount(pg, minlength=ng)
            brute_g = (m <= _FEW_RECTS) | (npg * m <= 10 * m + 2 * npg)
        brute = brute_g.take(pg)
        sel = np.flatnonzero(brute)
        if len(sel):
            blocked[sel] = self._blocked_all(sel, pg, dx, dy, boxes, pgp, pit, vx, vy)
        sel = np.flatnonzero(~brute)
        if len(sel):
            swept = ~brute_g
            x0, x1, y0, y1, rg = _pick(swept.take(rg), x0, x1, y0, y1, rg)
            kp = swept.take(pgp)
            blocked[sel] = self._sweep(
                vx, vy, pg.take(sel), dx.take(sel), dy.take(sel), boxes, (rg, x0, x1, y0, y1),
                pgp[kp], pit[kp], pgp, pit,
            )  # fmt: skip
        if lines:
            # Vertex-to-vertex segments along a grid line.
            sel = np.flatnonzero(~blocked & ((dx == 0) | (dy == 0)))
            if len(sel):
                g = pg.take(sel)
                vxs, vys = vx.take(g), vy.take(g)
                blocked[sel] = self._along_blocked(vxs, vys, vxs + dx.take(sel), vys + dy.take(sel))
        return ~blocked

    def _sweep(self, vx, vy, pg, dx, dy, boxes, rects, pgp, pit, pgp_all, pit_all) -> np.ndarray:
        """blocked per pair, by an angular sweep per group, directions as keys g * 8 + pseudo-angle.
        Between consecutive directions of item corners the first rectangle met along the ray is
        one fixed rectangle (disjoint interiors cannot swap order without a common entry point), so
        each target is tested against that one only, unless it lies exactly in line with a corner
        or pinch nearer than itself (exact integer test), when it may graze it: then against all.
        `rects` (group, relative box) are those of the groups swept, boxes all of them."""
        n = len(pg)
        ng = len(vx)
        blocked = np.zeros(n, dtype=bool)
        rg, x0, x1, y0, y1 = rects
        nrg = len(rg)
        # Item corners (rectangle by rectangle, then pinches) relative to their viewpoint: keys
        # nearly sorted already, by group.
        cx = np.concatenate(
            [
                np.stack([x0, x1, x1, x0], axis=1).ravel(),
                self.px.take(pit) - vx.take(pgp),
            ]
        )
        cy = np.concatenate(
            [
                np.stack([y0, y0, y1, y1], axis=1).ravel(),
                self.py.take(pit) - vy.take(pgp),
            ]
        )
        cg = np.concatenate([np.repeat(rg, 4), pgp])
        away = (cx != 0) | (cy != 0)  # a corner at the viewpoint has no direction
        with np.errstate(divide="ignore", invalid="ignore"):
            kc = cg * 8.0 + _pseudo(cx, cy)
        # Breakpoints (sorted, distinct) and the points a target exactly in line with, and farther
        # than, may graze: the corners, and the edges of a rectangle from its corner at the
        # viewpoint (as points at distance 0); the group ends (sentinels) graze nothing.
        atv = np.flatnonzero(~away[: 4 * nrg])
        # Corner c of rectangle r at the viewpoint: its cyclic neighbours c +- 1 give the edges.
        cc, rr = atv % 4, atv // 4
        nb = np.stack([rr * 4 + (cc + 1) % 4, rr * 4 + (cc + 3) % 4], axis=1).ravel()
        ia = np.concatenate([np.flatnonzero(away), nb])
        gs = np.arange(ng) * 8.0
        z = np.zeros(2 * ng)
        kall = np.concatenate([kc.take(ia), gs, gs + 4.0])
        order = np.argsort(kall, kind="stable")
        ks = kall.take(order)
        cxa = np.concatenate([cx.take(ia), z]).take(order)
        cya = np.concatenate([cy.take(ia), z]).take(order)
        d2 = cx * cx + cy * cy
        ad2 = np.concatenate([d2.take(ia[: len(ia) - len(nb)]), np.zeros(len(nb)), z + np.inf]).take(order)
        new = np.r_[True, ks[1:] != ks[:-1]]
        brk = ks[new]
        # Index in brk of every key: of the rectangle corners (-1 at the viewpoint) and group ends.
        bidx = np.empty(len(kall), dtype=np.int64)
        bidx[order] = np.cumsum(new) - 1
        na = len(ia) - len(nb)
        cb = np.full(4 * nrg, -1, dtype=np.int64)
        ar = ia[:na] < 4 * nrg
        cb[ia[:na][ar]] = bidx[:na][ar]
        g_start, g_end = bidx[len(ia) : len(ia) + ng], bidx[len(ia) + ng :]
        # Targets: the interval holding their direction.
        kt = pg * 8.0 + _pseudo(dx, dy)
        k = np.clip(np.searchsorted(brk, kt, side="right") - 1, 0, len(brk) - 2)
        amb = np.flatnonzero((kt - brk.take(k) < _AMB) | (brk.take(k + 1) - kt < _AMB))
        if len(amb):
            # Exactly in line with a nearer point (the sentinels have no direction: never).
            kta = kt.take(amb)
            a = np.searchsorted(ks, kta - _AMB, side="left")
            j, pos = _ranges(a, np.searchsorted(ks, kta + _AMB, side="right") - a)
            ex, ey = dx.take(amb).take(j), dy.take(amb).take(j)
            px, py = cxa.take(pos), cya.take(pos)
            line = (ex * py == ey * px) & (ex * px + ey * py > 0) & (ad2.take(pos) < ex * ex + ey * ey)
            hit = np.zeros(len(amb), dtype=bool)
            hit[j[line]] = True
            amb = amb[hit]
        one = np.ones(n, dtype=bool)
        one[amb] = False
        one = np.flatnonzero(one)
        if len(one) and nrg:
            # Owners of the intervals holding targets. A rectangle can only be met by rays strictly
            # inside its angular span: the run of intervals between its extreme corners' keys.
            ko = k.take(one)
            used = np.zeros(len(brk), dtype=bool)
            used[ko] = True
            uidx = np.flatnonzero(used)
            cu = np.concatenate([[0], np.cumsum(used)])  # used intervals before each breakpoint
            rel = kc[: 4 * nrg].reshape(nrg, 4) - (rg * 8.0)[:, None]
            cbr = cb.reshape(nrg, 4)
            cols = [(cbr[:, i] >= 0, rel[:, i], cbr[:, i]) for i in range(4)]
            big = len(brk)
            lo = np.minimum.reduce([np.where(a_, b_, big) for a_, _, b_ in cols])
            hi = np.maximum.reduce([np.where(a_, b_, -1) for a_, _, b_ in cols])
            rlo = np.minimum.reduce([np.where(a_, c_, np.inf) for a_, c_, _ in cols])
            rhi = np.maximum.reduce([np.where(a_, c_, -np.inf) for a_, c_, _ in cols])
            wrap = rhi - rlo > 2.0  # across the cut (a half turn is 2): [lo', 4) and [0, hi')
            if wrap.any():
                lo = np.where(
                    wrap, np.minimum.reduce([np.where(a_ & (c_ > 2.0), b_, big) for a_, c_, b_ in cols]), lo
                )
                hi = np.where(
                    wrap, np.maximum.reduce([np.where(a_ & (c_ <= 2.0), b_, -1) for a_, c_, b_ in cols]), hi
                )
            s1 = cu.take(lo)
            e2 = cu.take(hi)
            e1 = np.where(wrap, cu.take(g_end.take(rg)), e2)
            s2 = np.where(wrap, cu.take(g_start.take(rg)), 0)
            e2 = np.where(wrap, e2, 0)
            starts = np.concatenate([s1, s2])
            cnts = np.maximum(np.concatenate([e1 - s1, e2 - s2]), 0)
            best = np.full(len(brk), np.inf)
            own = np.full(len(brk), -1, dtype=np.int64)
            for a, b in _run_chunks(cnts, _CHUNK):
                j, ui = _ranges(starts[a:b], cnts[a:b])
                rr = (j + a) % nrg
                iv = uidx.take(ui)
                ux, uy = _unpseudo(0.5 * (brk.take(iv) + brk.take(iv + 1)) - rg.take(rr) * 8.0)
                lo_, hi_ = _slab(ux, uy, x0.take(rr), x1.take(rr), y0.take(rr), y1.take(rr))
                ent = np.where((lo_ < hi_) & (hi_ > 0), np.maximum(lo_, 0.0), np.inf)
                cb_ = np.full(len(brk), np.inf)
                np.minimum.at(cb_, iv, ent)
                win = np.flatnonzero(np.isfinite(ent) & (ent == cb_.take(iv)))
                co = np.full(len(brk), -1, dtype=np.int64)
                co[iv.take(win)] = rr.take(win)
                own = np.where(cb_ < best, co, own)
                best = np.minimum(best, cb_)
            o = own.take(ko)
            sel, o = _pick(o >= 0, one, o)
            # The ray meets the owner: the segment does iff it gets past the entry on both axes (a
            # ray only grazing the owner would have a corner nearer than the target in line).
            ex, ey = dx.take(sel), dy.take(sel)
            inx = np.where(ex > 0, x0.take(o) < ex, np.where(ex < 0, x1.take(o) > ex, True))
            blocked[sel] = inx & np.where(ey > 0, y0.take(o) < ey, np.where(ey < 0, y1.take(o) > ey, True))
        if len(amb):
            blocked[amb] = self._blocked_all(amb, pg, dx, dy, boxes, pgp_all, pit_all, vx, vy)
        return blocked

    def _blocked_all(self, sel, pg, dx, dy, boxes, pgp, pit, vx, vy) -> np.ndarray:
        """Full test of the pairs sel against every rectangle (boxes relative to the viewpoint, per
        incidence: CSR rptr) and pinch (group pgp, index pit) of their group."""
        rptr, x0, x1, y0, y1 = boxes
        out = np.zeros(len(sel), dtype=bool)
        g = pg.take(sel)
        dxs, dys = dx.take(sel), dy.take(sel)
        pptr = np.concatenate([[0], np.cumsum(np.bincount(pgp, minlength=len(vx)))])
        nr, npn = np.diff(rptr).take(g), np.diff(pptr).take(g)
        for a, b in _run_chunks(nr + npn, _CHUNK):
            j, pos = _ranges(rptr.take(g[a:b]), nr[a:b])
            if len(j):
                j += a
                ex, ey = dxs.take(j), dys.take(j)
                hit = _meets(ex, ey, x0.take(pos), x1.take(pos), y0.take(pos), y1.take(pos))
                out[j[hit]] = True
            j, pos = _ranges(pptr.take(g[a:b]), npn[a:b])
            if len(j):
                j += a
                gg = g.take(j)
                qx = self.px.take(pit.take(pos)) - vx.take(gg)
                qy = self.py.take(pit.take(pos)) - vy.take(gg)
                ex, ey = dxs.take(j), dys.take(j)
                on = (ex * qy == ey * qx) & (ex * qx + ey * qy > 0) & (qx * qx + qy * qy < ex * ex + ey * ey)
                out[j[on]] = True
        return out

    def _along_blocked(self, vx, vy, tx, ty) -> np.ndarray:
        """Axis-parallel vertex-to-vertex segments: some unit of it has blocked cells on both sides."""
        out = np.zeros(len(tx), dtype=bool)
        h = ty == vy
        if h.any():
            j = vy[h].astype(np.int64)
            a = np.minimum(tx[h], vx[h]).astype(np.int64)
            b = np.maximum(tx[h], vx[h]).astype(np.int64)
            out[h] = self.hcum[b, j] - self.hcum[a, j] > 0
        v = ~h
        if v.any():
            i = vx[v].astype(np.int64)
            a = np.minimum(ty[v], vy[v]).astype(np.int64)
            b = np.maximum(ty[v], vy[v]).astype(np.int64)
            out[v] = self.vcum[i, b] - self.vcum[i, a] > 0
        return out


# ---------------------------------------------------------------- candidate enumeration


class _Polar:
    """Points binned by distance from S (bin 0: r < 1, bin b >= 1: rho**(b-1) <= r < rho**b) and
    sorted by direction within each bin, as keys bin * 8 + direction + pi. Queries give runs of
    this order: (owner, start, count)."""

    def __init__(self, r: np.ndarray, th: np.ndarray, rho: float) -> None:
        self.lr = float(np.log(rho))
        self.r = r
        self.th = th
        self._sorted = None

    def _sort(self):
        if self._sorted is None:
            self.bins = self.bin_of(self.r)
            key = self.bins * 8.0 + (self.th + np.pi)
            order = np.argsort(key, kind="stable")
            self._sorted = (key.take(order), order)
        return self._sorted

    def bin_of(self, r):
        return np.where(r < 1.0, 0, 1 + np.floor(np.log(np.maximum(r, 1.0)) / self.lr)).astype(np.int64)

    def inner(self, b):
        return np.where(b == 0, 0.0, np.exp((b - 1) * self.lr) * (1.0 - 1e-9))

    def outer(self, b):
        return np.exp(b * self.lr) * (1.0 + 1e-9)

    def select(self, live):
        """(keys, points) of the live points, in order."""
        key, order = self._sort()
        i = np.flatnonzero(live.take(order))
        return key.take(i), order.take(i)

    @staticmethod
    def _runs_of(keys, q, b, lo, hi):
        """Runs of the points of bin b with direction (+ pi) in [lo, hi] (lo >= -pi, lo <= hi <=
        lo + 2 pi), split at the cut, for queries owned by q."""
        wl = lo < 0.0
        wh = hi > _TWO_PI
        a1 = np.where(wl, 0.0, lo)
        b1 = np.where(wh, _TWO_PI, hi)
        a2 = np.where(wl, lo + _TWO_PI, 0.0)
        b2 = np.where(wl, _TWO_PI, np.where(wh, hi - _TWO_PI, -1.0))
        base = b * 8.0
        lo_k = np.stack([base + a1, base + a2], axis=1).ravel()
        hi_k = np.stack([base + b1, base + b2], axis=1).ravel()
        qq = np.repeat(q, 2)
        lo_k, hi_k, qq = _pick(lo_k <= hi_k, lo_k, hi_k, qq)
        a = np.searchsorted(keys, lo_k, side="left")
        n = np.searchsorted(keys, hi_k, side="right") - a
        return _pick(n > 0, qq, a, n)

    def cone_cost(self, live, ru, c) -> int:
        """Queries of cone(): source-bin pairs."""
        if not live.any():
            return 0
        bmax = int(self.bin_of(self.r[live]).max())
        return int(np.maximum(bmax - self.bin_of(np.maximum(c[c <= ru], 0.0)) + 1, 0).sum())

    def cone(self, keys, ru, thu, c, cprev, wsg, wphi, wad):
        """Runs of live points t with |St| - |ut| >= c[u] (up to a margin), for sources u at distance
        ru and direction thu from S, owned by the source and in its order. Left out: points with
        |St| - |ut| >= cprev[u] (surely), and where wsg[u] != 0 those on the wrong side of the line
        through u along d (wsg * cross(d, t - u) < 0), d at angle wphi[u] with
        cross(d, S - u) / |d| = wad[u].

        In polar coordinates about S the cone behind u is cos(th_t - th_u) >= f(|St|) with
        f(r) = c / |Su| + (|Su|^2 - c^2) / (2 r |Su|), decreasing in r when |c| <= |Su|: a window
        in direction per distance bin, widest at the bin's outer radius. On a circle of radius r the
        side condition is wsg * (sin(th_t - wphi) - a) >= 0 with a = -wad / r, monotone in r: an arc
        per bin."""
        nul = np.zeros(0, dtype=np.int64)
        if len(keys) == 0 or len(ru) == 0:
            return nul, nul, nul
        bmax = int(keys[-1] // 8.0)
        c = c - 1e-9 * (1.0 + np.abs(c))
        full = c <= -ru
        bl = np.where(full, 0, self.bin_of(np.maximum(c, 0.0)))
        s, b = _ranges(bl, np.where(c <= ru, np.maximum(bmax - bl + 1, 0), 0))
        if len(s) == 0:
            return nul, nul, nul
        cs, rs = c.take(s), ru.take(s)
        outer = self.outer(b)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            f = np.where(full.take(s), -1.0, cs / rs + (rs * rs - cs * cs) / (2.0 * outer * rs))
            s, b, f, outer = _pick(f <= 1.0 + 1e-12, s, b, f, outer)
            delta = np.minimum(np.arccos(np.clip(f - 1e-12, -1.0, 1.0)) + 1e-9, np.pi)
            # The previous round's cone, narrowest at the bin's inner radius.
            cp, rs = cprev.take(s), ru.take(s)
            cp = cp + 1e-9 * (1.0 + np.abs(cp))
            inner = self.inner(b)
            fp = cp / rs + (rs * rs - cp * cp) / (2.0 * inner * rs)
            ok = (cp > -rs) & (cp <= rs) & (inner >= cp) & (inner > 0) & (fp <= 1.0) & (delta < np.pi)
            din = np.where(ok, np.arccos(np.clip(fp, -1.0, 1.0)) - 1e-9, -np.inf)
            # Side arc [alpha, alpha + ell] (relative to th_u): the union over the bin's radii.
            sg, ad = wsg.take(s), wad.take(s)
            a_in = np.where(
                inner > 0,
                -ad / inner,
                np.where(ad > 0, -np.inf, np.where(ad < 0, np.inf, 0.0)),
            )
            a_out = -ad / outer
            am = np.where(sg > 0, np.minimum(a_in, a_out), np.maximum(a_in, a_out))
            asn = np.arcsin(np.clip(am, -1.0, 1.0))
            alpha = _wrap(np.where(sg > 0, asn, np.pi - asn) + wphi.take(s) - thu.take(s)) - 1e-9
            ell = np.where(sg > 0, np.pi - 2.0 * asn, np.pi + 2.0 * asn) + 2e-9
            ell = np.where(
                (sg == 0) | ((sg > 0) & (am <= -1.0)) | ((sg < 0) & (am >= 1.0)),
                4.0 * np.pi,
                ell,
            )
            ell = np.where(((sg > 0) & (am > 1.0)) | ((sg < 0) & (am < -1.0)), -1.0, ell)
        # The window [-delta, delta] cut by the arc: [max(-delta, alpha), min(delta, alpha + ell)]
        # and [-delta, min(delta, alpha + ell - 2 pi)]; each less the inner (-din, din).
        wide = ell >= _TWO_PI
        p0 = np.where(wide, -delta, np.maximum(-delta, alpha))
        q0 = np.where(wide, delta, np.minimum(delta, alpha + ell))
        q1 = np.where(wide, -np.inf, np.minimum(delta, alpha + ell - _TWO_PI))
        has_in = din > 0
        los, his = [], []
        for p_, q_ in ((p0, q0), (-delta, q1)):
            los += [p_, np.where(has_in, np.maximum(p_, din), np.inf)]
            his += [np.where(has_in, np.minimum(q_, -din), q_), q_]
        mid = thu.take(s) + np.pi
        lo = mid[:, None] + np.stack(los, axis=1)
        hi = mid[:, None] + np.stack(his, axis=1)
        i = np.flatnonzero((lo <= hi).ravel())
        return self._runs_of(
            keys,
            np.repeat(s, 4).take(i),
            np.repeat(b, 4).take(i),
            lo.ravel().take(i),
            hi.ravel().take(i),
        )

    def ellipse_cost(self, live, rt, L) -> int:
        """Queries of ellipse(): target-bin pairs."""
        if not live.any() or len(rt) == 0:
            return 0
        self._sort()
        bmax = int(self.bins[live].max())
        return int((np.minimum(self.bin_of(0.5 * (L + rt)), bmax) + 1).sum())

    def ellipse(self, keys, rt, tht, L):
        """Runs of live points u with |Su| + |ut| <= L[t] (up to a margin), for targets t at distance
        rt and direction tht from S, owned by the target: cos(th_u - th_t) >= g(|Su|) with
        g(r) = L / |St| - (L^2 - |St|^2) / (2 r |St|), increasing in r, and |Su| <= (L + |St|) / 2."""
        nul = np.zeros(0, dtype=np.int64)
        if len(keys) == 0 or len(rt) == 0:
            return nul, nul, nul
        bmax = int(keys[-1] // 8.0)
        L = L + 1e-9 * (1.0 + L)
        top = np.minimum(self.bin_of(0.5 * (L + rt)), bmax)
        t, b = _ranges(np.zeros(len(rt), dtype=np.int64), top + 1)
        inner = self.inner(b)
        Lt, r = L.take(t), rt.take(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            gq = np.where(inner > 0, Lt / r - (Lt * Lt - r * r) / (2.0 * inner * r), -1.0)
        t, b, gq = _pick(gq <= 1.0 + 1e-12, t, b, gq)
        delta = np.arccos(np.clip(gq - 1e-12, -1.0, 1.0)) + 1e-9
        mid = tht.take(t) + np.pi
        whole = delta >= np.pi
        return self._runs_of(
            keys,
            t,
            b,
            np.where(whole, 0.0, mid - delta),
            np.where(whole, _TWO_PI, mid + delta),
        )


def _candidates(tpol, spol, tlive, slive, c, cprev, sigma, wedge, every):
    """Chunks of (source, target) pairs, each sorted by source: live targets t in the cone of live
    source u (|St| - |ut| >= c[u]; sources and targets binned in spol and tpol), enumerated from
    whichever side needs fewer queries; `every`: all pairs of live sources and targets."""
    r_s = spol.r
    src = np.flatnonzero(slive & (c <= r_s))
    tg = np.flatnonzero(tlive)
    if len(src) == 0 or len(tg) == 0:
        return
    if every:
        step = max(1, _CHUNK // len(tg))
        for i in range(0, len(src), step):
            ss = src[i : i + step]
            yield np.repeat(ss, len(tg)), np.tile(tg, len(ss))
        return
    sl = np.zeros(len(r_s), dtype=bool)
    sl[src] = True
    r_t = tpol.r.take(tg)
    L = r_t + sigma  # |Su| + |ut| <= d(u) + |ut| <= |St| + sigma: the target's ellipse
    if tpol.cone_cost(tlive, r_s.take(src), c.take(src)) <= spol.ellipse_cost(sl, r_t, L):
        keys, pts = tpol.select(tlive)
        wsg, wphi, wad = (w.take(src) for w in wedge)
        q, a, n = tpol.cone(
            keys,
            r_s.take(src),
            spol.th.take(src),
            c.take(src),
            cprev.take(src),
            wsg,
            wphi,
            wad,
        )
        yield from _chunks(src.take(q), pts, a, n, by_owner=True)
    else:
        keys, pts = spol.select(sl)
        q, a, n = spol.ellipse(keys, r_t, tpol.th.take(tg), L)
        yield from _chunks(tg.take(q), pts, a, n, by_owner=False)


def _chunks(owner, pts, a, n, by_owner):
    """Flatten runs (owner, start, count) of pts into (source, target) chunks of bounded size."""
    for i, j in _run_chunks(n, _CHUNK):
        k, pos = _ranges(a[i:j], n[i:j])
        o = owner[i:j].take(k)
        p = pts.take(pos)
        if by_owner:
            yield o, p
        else:
            order = np.argsort(p, kind="stable")
            yield p.take(order), o.take(order)


# ---------------------------------------------------------------- the field


def geodesic_field(
    passable: np.ndarray,
    source: tuple[int, int],
    cell_size: float,
    origin: Point = (0.0, 0.0),
) -> GeodesicField:
    """Exact Euclidean geodesic distance from the centre of `source` to every cell centre."""
    p = np.asarray(passable, dtype=bool)
    cols, rows = p.shape
    reach = reachable(p, source)
    dist = np.full((cols, rows), np.inf)
    parent = np.full((cols, rows), -1, dtype=np.int64)
    d = float(cell_size)
    ox, oy = float(origin[0]), float(origin[1])
    if not reach.any():
        return GeodesicField(dist, parent, np.zeros((0, 2)), np.zeros(0))
    sx, sy = source[0] + 0.5, source[1] + 0.5
    scene = _Scene(~reach, sx, sy)
    nx, ny = scene.nodes[:, 0], scene.nodes[:, 1]
    k_nodes = len(nx)

    ci, cj = np.nonzero(reach)
    tx = ci + 0.5
    ty = cj + 0.5
    rt = np.hypot(tx - sx, ty - sy)
    tht = np.arctan2(ty - sy, tx - sx)
    rn = np.hypot(nx - sx, ny - sy)
    thn = np.arctan2(ny - sy, nx - sx)

    # Straight from S, by angular sectors around S.
    allx = np.concatenate([tx, nx])
    ally = np.concatenate([ty, ny])
    allr = np.concatenate([rt, rn])
    ns = int(np.clip(scene.nr // 8, 1, 64))
    sw = _TWO_PI / ns
    sec = np.minimum(((np.concatenate([tht, thn]) + np.pi) / sw).astype(np.int64), ns - 1)
    tgt = np.flatnonzero(allr > 0)
    tgt = tgt.take(np.argsort(sec.take(tgt), kind="stable"))
    lo_s = -np.pi + np.arange(ns) * sw
    rmax = np.zeros(ns)
    np.maximum.at(rmax, sec, allr)
    ptr, items = scene.incident(lo_s, lo_s + sw, np.zeros(ns), rmax)
    vis = np.ones(len(allx), dtype=bool)
    vis[tgt] = scene.visible(
        np.full(ns, sx),
        np.full(ns, sy),
        ptr,
        items,
        sec.take(tgt),
        allx.take(tgt) - sx,
        ally.take(tgt) - sy,
        False,
    )
    cell_vis = vis[: len(tx)]
    dist[ci[cell_vis], cj[cell_vis]] = rt[cell_vis]

    node_dist = np.full(k_nodes, np.inf)
    if k_nodes:
        rho = max(1.08, float(np.hypot(cols, rows)) ** (1.0 / _NBIN))
        npol = _Polar(rn, thn, rho)
        node_dist = _corner_distances(scene, npol, vis[len(tx) :])
        cpol = _Polar(rt, tht, rho)
        _cells_from_corners(scene, npol, cpol, node_dist, tx, ty, ~cell_vis, ci, cj, dist, parent)

    return GeodesicField(
        dist=dist * d,
        parent=parent,
        nodes=np.stack([ox + nx * d, oy + ny * d], axis=1) if k_nodes else np.zeros((0, 2)),
        node_dist=node_dist * d,
    )


def _corner_distances(scene: _Scene, pol: _Polar, seen: np.ndarray) -> np.ndarray:
    """Exact geodesic distance of every corner: Dijkstra over the visibility edges found in rounds
    of growing slack sigma. A corner whose shortest path found so far is at most |Su| + sigma is
    settled: each edge of a path that short has excess (|Su| + |uv| - |Sv|) at most sigma, and every
    edge u -> v with d(u) + |uv| <= |Sv| + sigma, tangent at u, into an unsettled v has been tested.
    Keeps the edges (scene.edges, source index k = S) for the wedges."""
    rn = pol.r
    k = len(rn)
    nx, ny = scene.nodes[:, 0], scene.nodes[:, 1]
    qx, qy = scene.quads[:, 0], scene.quads[:, 1]
    D = np.where(seen, rn, np.inf)
    done = seen.copy()
    src_e = [np.full(int(seen.sum()), k)]
    dst_e = [np.flatnonzero(seen)]
    w_e = [rn[seen]]
    lb_prev = np.full(k, np.inf)
    sig_prev = 0.0
    sigma = _SIGMA1
    cap = 8.0 * (k + 1) * (1.0 + float(rn.max()))
    every = np.ones(k, dtype=bool)
    nowedge = (np.zeros(k),) * 3
    # Few pairs: all at once. (Or, which cannot happen as corners are reachable, sigma outgrows
    # every path.)
    small = k * int((~done).sum()) <= _FEW
    while not done.all():
        last = small or sigma > cap
        lb = np.where(done, D, rn + sig_prev)  # lower bounds of d(u)
        c = lb - sigma if not last else np.full(k, -np.inf)
        sig = 1e15 if last else sigma
        for s, t in _candidates(pol, pol, ~done, every, c, lb_prev - sig_prev, sig, nowedge, last):
            wx = nx.take(t) - nx.take(s)
            wy = ny.take(t) - ny.take(s)
            ok = (s != t) & ((wx * qx.take(s)) * (wy * qy.take(s)) <= 0)  # tangent at u
            s, t, wx, wy = _pick(ok, s, t, wx, wy)
            L = np.hypot(wx, wy)
            r = rn.take(t)
            tol = _TOL * (1.0 + r)
            ok = ~(lb_prev.take(s) + L <= r + sig_prev + tol)  # not tested last round
            if not last:
                ok &= lb.take(s) + L <= r + sigma + tol
            s, t, wx, wy, L, r = _pick(ok, s, t, wx, wy, L, r)
            vis = scene.visible_pairs(s, nx, ny, wx, wy, c, r, pol.th.take(t), lines=True)
            s, t, L = _pick(vis, s, t, L)
            src_e.append(s)
            dst_e.append(t)
            w_e.append(L)
        S, T, W = np.concatenate(src_e), np.concatenate(dst_e), np.concatenate(w_e)
        _, first = np.unique(S * (k + 1) + T, return_index=True)  # csr_matrix would add duplicates
        g = csr_matrix((W[first], (S[first], T[first])), shape=(k + 1, k + 1))
        D = dijkstra(g, directed=True, indices=k)[:k]
        done = D <= rn + sigma + _TOL * (1.0 + rn)
        if last:
            break
        lb_prev = lb
        sig_prev = sigma
        sigma *= _GROW1
    scene.edges = (np.concatenate(src_e), np.concatenate(dst_e), np.concatenate(w_e))
    return D


def _wedges(scene: _Scene, D: np.ndarray):
    """Per corner, how a taut path may continue after bending round it, from its shortest-path
    arrivals (ties included): mode 0 never (no arrival tangent to the obstacle), 1 the wedge of its
    one arrival direction (sign, ddx, ddy), 2 either side (several arrival directions)."""
    nodes = scene.nodes
    k = len(nodes)
    S, T, W = scene.edges
    fromS = S == k
    s1 = np.minimum(S, k - 1)
    tie = np.where(fromS, 0.0, D[s1]) + W <= D[T] + _TOL * (1.0 + D[T])
    T, fromS, s1 = T[tie], fromS[tie], s1[tie]
    ddx = nodes[T, 0] - np.where(fromS, scene.sx, nodes[s1, 0])
    ddy = nodes[T, 1] - np.where(fromS, scene.sy, nodes[s1, 1])
    qx, qy = scene.quads[T, 0], scene.quads[T, 1]
    c1 = -ddy * qx
    c2 = ddx * qy
    tang = (c1 * c2 >= 0) & ((c1 != 0) | (c2 != 0))
    T, ddx, ddy, c1, c2 = T[tang], ddx[tang], ddy[tang], c1[tang], c2[tang]
    ix = np.rint(2 * ddx).astype(np.int64)  # doubled coordinates are integers
    iy = np.rint(2 * ddy).astype(np.int64)
    gg = np.maximum(np.gcd(ix, iy), 1)
    ix //= gg
    iy //= gg
    m = scene.m
    key = np.unique(((T * m + ix + m // 2) * m + iy + m // 2) * 2 + (c1 + c2 > 0))
    T = key // (2 * m * m)
    nd = np.bincount(T, minlength=k)
    mode = np.where(nd == 0, 0, np.where(nd == 1, 1, 2))
    one = nd[T] == 1
    key, T = key[one], T[one]
    wsg = np.zeros(k)
    wdx = np.zeros(k)
    wdy = np.zeros(k)
    wsg[T] = np.where(key % 2 == 1, 1.0, -1.0)
    wdx[T] = (key // (2 * m)) % m - m // 2
    wdy[T] = (key // 2) % m - m // 2
    return mode, wsg, wdx, wdy


def _cells_from_corners(scene, npol, cpol, D, tx, ty, live, ci, cj, dist, parent) -> None:
    """Cells not seen from S: the best visible corner, by certified rounds of growing slack sigma.
    A cell with a visible corner giving at most |St| + sigma is settled: every corner that could
    give less (d(u) + |ut| <= |St| + sigma) has been tested."""
    nx, ny = scene.nodes[:, 0], scene.nodes[:, 1]
    qx, qy = scene.quads[:, 0], scene.quads[:, 1]
    rt = cpol.r
    mode, wsg, wdx, wdy = _wedges(scene, D)
    active = mode > 0
    # Sign of the turn of each one-wedge corner (0 for the others), and its arrival line as a cut
    # of its candidate cone.
    sg1 = np.where(mode == 1, wsg, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        wad = np.where(
            mode == 1,
            (wdx * (scene.sy - ny) - wdy * (scene.sx - nx)) / np.hypot(wdx, wdy),
            0.0,
        )
    wedge = (sg1, np.arctan2(wdy, wdx), wad)
    live = live.copy()
    small = int(active.sum()) * int(live.sum()) <= _FEW  # as for the corners
    sig_prev = 0.0
    sigma = _SIGMA2
    cap = 8.0 * (len(rt) + 1) * (1.0 + float(rt.max()))
    while live.any():
        last = small or sigma > cap
        c = D - sigma if not last else np.full(len(D), -np.inf)
        vs, vt, vv = [], [], []
        sig = 1e15 if last else sigma
        for s, t in _candidates(cpol, npol, live, active, c, D - sig_prev, sig, wedge, last):
            st = _runs(s)
            n = np.diff(np.r_[st, len(s)])
            us = s.take(st)
            wx = tx.take(t) - np.repeat(nx.take(us), n)
            wy = ty.take(t) - np.repeat(ny.take(us), n)
            a1 = wx * np.repeat(qy.take(us), n)  # cross(w, (0, qy))
            a2 = wy * np.repeat(-qx.take(us), n)  # cross(w, (qx, 0))
            # Tangent at u (both edges on one side of w) and, for a one-wedge corner, on the side
            # of its turn: sg * a1 > 0 and sg * cross(d, w) >= 0.
            sg = np.repeat(sg1.take(us), n)
            ok = (a1 * a2 > 0) & (sg * a1 >= 0)
            ok &= sg * (np.repeat(wdx.take(us), n) * wy - np.repeat(wdy.take(us), n) * wx) >= 0
            s, t, wx, wy = _pick(ok, s, t, wx, wy)
            val = D.take(s) + np.hypot(wx, wy)
            r = rt.take(t)
            tol = _TOL * (1.0 + r)
            ok = val > r + sig_prev + tol  # not tested last round
            if not last:
                ok &= val <= r + sigma + tol
            s, t, wx, wy, val, r = _pick(ok, s, t, wx, wy, val, r)
            vis = scene.visible_pairs(s, nx, ny, wx, wy, c, r, cpol.th.take(t), lines=False)
            s, t, val = _pick(vis, s, t, val)
            vs.append(s)
            vt.append(t)
            vv.append(val)
        if vs and sum(len(x) for x in vs):
            s, t, val = np.concatenate(vs), np.concatenate(vt), np.concatenate(vv)
            # Per cell the least value; among ties the corner first in Dijkstra order.
            order = np.argsort(t, kind="stable")
            s, t, val = s.take(order), t.take(order), val.take(order)
            st = _runs(t)
            mn = np.minimum.reduceat(val, st)
            near = val <= np.repeat(mn + _TOL * (1.0 + mn), np.diff(np.r_[st, len(t)]))
            s, t, val = _pick(near, s, t, val)
            st = _runs(t)
            if len(st) < len(t):
                order = np.lexsort((s, D.take(s), t))
                s, t, val = s.take(order), t.take(order), val.take(order)
                st = _runs(t)
            s, t, val = s.take(st), t.take(st), val.take(st)
            dist[ci.take(t), cj.take(t)] = val
            parent[ci.take(t), cj.take(t)] = s
            live[t] = False
        if last:
            break
        sig_prev = sigma
        sigma *= _GROW2
