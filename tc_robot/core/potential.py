"""V̄: the Euclidean shortest-path length (taut string) from S to every cell centre of a grid region.

The region is the union of the closed squares of the passable cells 4-connected to the source;
everything else (other cells, outside the array) is an obstacle whose interior paths may not enter.
A path may graze obstacle corners and run along their edges, but not slip between two obstacle
cells that touch only at a corner (a pinch).

Method (exact): shortest paths bend only at convex corners of the obstacle region. Dijkstra over
those corners, expanding a corner only into the wedge where a taut path can continue after bending
round it, with exact segment-visibility tests; every cell takes the best visible bend point. All
geometry is done in grid units, where corners are integers and centres half-integers, so every
visibility predicate compares exactly representable rationals: ties (grazing a corner) are exact.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tc_robot.core.geometry import Point, cells_to_rects

_FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
# Relative tolerance (grid units) for "strictly shorter" and ties.
_TOL = 1e-9
# Targets x rectangles per vectorised visibility chunk (memory bound).
_CHUNK = 1 << 21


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


class _Scene:
    """Obstacles of one region in grid units: open rectangles and pinch vertices."""

    def __init__(self, blocked: np.ndarray) -> None:
        rects = cells_to_rects(blocked)
        r = np.asarray(rects, dtype=float).reshape(-1, 4)
        self.x0, self.y0, self.x1, self.y1 = r[:, 0], r[:, 1], r[:, 2], r[:, 3]
        b = np.pad(blocked, 1, constant_values=True)
        sw, se, nw, ne = b[:-1, :-1], b[1:, :-1], b[:-1, 1:], b[1:, 1:]
        count = sw.astype(np.int8) + se + nw + ne
        pinch = (count == 2) & ((sw & ne) | (se & nw))
        pi, pj = np.nonzero(pinch)
        self.pinch = np.stack([pi, pj], axis=1).astype(float)
        # Bend points: convex corners, one blocked cell of four. A pinch vertex is never one: any
        # taut bend there would pass from one free quadrant to the opposite one through the pinch.
        nodes, quads = [], []
        single = count == 1
        for quad, qx, qy in ((sw, -1, -1), (se, 1, -1), (nw, -1, 1), (ne, 1, 1)):
            ii, jj = np.nonzero(single & quad)
            nodes.append(np.stack([ii, jj], axis=1))
            quads.append(np.tile([qx, qy], (len(ii), 1)))
        # A vertex-to-vertex segment along a grid line between two blocked cells touches no open
        # rectangle (they are separate) yet runs inside the obstacle: prefix counts of such unit
        # edges, horizontal (hcum[i, j]: units x < i on line y = j) and vertical.
        hb = b[1:-1, :-1] & b[1:-1, 1:]  # (cols, rows + 1): unit edge [i, i+1] on line j
        vb = b[:-1, 1:-1] & b[1:, 1:-1]  # (cols + 1, rows): unit edge [j, j+1] on line i
        self.hcum = np.concatenate([np.zeros((1, hb.shape[1]), np.int64), np.cumsum(hb, axis=0)])
        self.vcum = np.concatenate([np.zeros((vb.shape[0], 1), np.int64), np.cumsum(vb, axis=1)], axis=1)
        self.nodes = np.concatenate(nodes).astype(float) if nodes else np.zeros((0, 2))
        self.quads = np.concatenate(quads).astype(float) if quads else np.zeros((0, 2))

    def visible(
        self, vx: float, vy: float, tx: np.ndarray, ty: np.ndarray, *, direct: bool = False
    ) -> np.ndarray:
        """bool per target: the segment (vx, vy) -> (tx, ty) enters no obstacle interior and passes
        through no pinch vertex. Targets never coincide with (vx, vy)."""
        n = len(tx)
        if n == 0:
            return np.ones(0, dtype=bool)
        ok = self._visible(vx, vy, tx, ty, direct)
        if vx == int(vx) and vy == int(vy):
            ax = ok & ((tx == vx) | (ty == vy))
            if ax.any():
                ok[ax] = ~self._along_blocked(vx, vy, tx[ax], ty[ax])
        return ok

    def _along_blocked(self, vx: float, vy: float, tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
        """Axis-parallel vertex-to-vertex segments: some unit of it has blocked cells on both sides."""
        out = np.zeros(len(tx), dtype=bool)
        h = ty == vy
        if h.any():
            j = int(vy)
            a = np.minimum(tx[h], vx).astype(np.int64)
            b = np.maximum(tx[h], vx).astype(np.int64)
            out[h] = self.hcum[b, j] - self.hcum[a, j] > 0
        v = ~h
        if v.any():
            i = int(vx)
            a = np.minimum(ty[v], vy).astype(np.int64)
            b = np.maximum(ty[v], vy).astype(np.int64)
            out[v] = self.vcum[i, b] - self.vcum[i, a] > 0
        return out

    def _visible(self, vx: float, vy: float, tx: np.ndarray, ty: np.ndarray, direct: bool) -> np.ndarray:
        n = len(tx)
        ok = np.ones(n, dtype=bool)
        # Only obstacles meeting the bounding box of the segments can matter.
        lox, hix = min(vx, float(tx.min())), max(vx, float(tx.max()))
        loy, hiy = min(vy, float(ty.min())), max(vy, float(ty.max()))
        sel = (self.x1 > lox) & (self.x0 < hix) & (self.y1 > loy) & (self.y0 < hiy)
        rx0, rx1 = self.x0[sel] - vx, self.x1[sel] - vx
        ry0, ry1 = self.y0[sel] - vy, self.y1[sel] - vy
        px, py = self.pinch[:, 0] - vx, self.pinch[:, 1] - vy
        selp = (
            ((px != 0) | (py != 0))
            & (px + vx >= lox)
            & (px + vx <= hix)
            & (py + vy >= loy)
            & (py + vy <= hiy)
        )
        px, py = px[selp], py[selp]
        nr, npn = len(rx0), len(px)
        if nr == 0 and npn == 0:
            return ok
        dx = tx - vx
        dy = ty - vy
        if direct or n * (nr + npn) <= 50_000:
            return ~_blocked_direct(dx, dy, rx0, rx1, ry0, ry1, px, py)
        # Angular sweep: between consecutive silhouette directions the first obstacle along the ray
        # is one fixed rectangle (disjoint interiors cannot swap order without a common entry
        # point), so each target is tested against that one rectangle only. Targets within 1e-9 rad
        # of a silhouette or pinch direction (rays exactly through corners) get the full test.
        cx, cy = 0.5 * (rx0 + rx1), 0.5 * (ry0 + ry1)
        thc = np.arctan2(cy, cx)
        cxs = np.stack([rx0, rx1, rx1, rx0], axis=1)
        cys = np.stack([ry0, ry0, ry1, ry1], axis=1)
        rel = _wrap(np.arctan2(cys, cxs) - thc[:, None])
        rel[(cxs == 0) & (cys == 0)] = np.nan  # a corner at the viewpoint has no direction
        rlo = np.nanmin(rel, axis=1)
        rhi = np.nanmax(rel, axis=1)
        bps = np.concatenate([_wrap(thc + rlo), _wrap(thc + rhi), np.arctan2(py, px), [-np.pi, np.pi]])
        brk = np.unique(bps)
        mids = 0.5 * (brk[:-1] + brk[1:])
        owner = np.full(len(mids), -1, dtype=np.int64)
        if nr:
            inside = _wrap(mids[:, None] - thc[None, :])
            inside = (inside > rlo[None, :]) & (inside < rhi[None, :])
            ent = _ray_entry(np.cos(mids), np.sin(mids), rx0, rx1, ry0, ry1)
            ent = np.where(inside, ent, np.inf)
            best = np.argmin(ent, axis=1)
            has = np.isfinite(ent[np.arange(len(mids)), best])
            owner[has] = best[has]
        th = np.arctan2(dy, dx)
        k = np.clip(np.searchsorted(brk, th, side="right") - 1, 0, len(mids) - 1)
        amb = (np.abs(th - brk[k]) < 1e-9) | (np.abs(brk[k + 1] - th) < 1e-9)
        own = owner[k]
        one = ~amb & (own >= 0)
        if one.any():
            o = own[one]
            lo, hi = _slab(dx[one], dy[one], rx0[o], rx1[o], ry0[o], ry1[o])
            ok[one] = ~((lo < hi) & (lo < 1.0) & (hi > 0.0))
        if amb.any():
            ok[amb] = ~_blocked_direct(dx[amb], dy[amb], rx0, rx1, ry0, ry1, px, py)
        return ok


def _wrap(a):
    """Angles to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def _slab(dx, dy, x0, x1, y0, y1):
    """Parameter interval (lo, hi) of (0,0) + t (dx, dy) inside the open rectangle, elementwise
    (broadcasting); empty when lo >= hi. Exact for the half-integer inputs used here."""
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


def _ray_entry(ux, uy, x0, x1, y0, y1) -> np.ndarray:
    """(M, R): where the ray (0,0) + t u, t >= 0, enters each open rectangle (inf if it does not)."""
    lo, hi = _slab(ux[:, None], uy[:, None], x0[None, :], x1[None, :], y0[None, :], y1[None, :])
    return np.where((lo < hi) & (hi > 0), np.maximum(lo, 0.0), np.inf)


def _blocked_direct(dx, dy, x0, x1, y0, y1, px, py) -> np.ndarray:
    """Per segment (0,0) -> (dx, dy): meets an open rectangle or passes through a pinch vertex."""
    n = len(dx)
    out = np.zeros(n, dtype=bool)
    if len(x0):
        step = max(1, _CHUNK // len(x0))
        for k in range(0, n, step):
            sl = slice(k, k + step)
            lo, hi = _slab(dx[sl, None], dy[sl, None], x0[None, :], x1[None, :], y0[None, :], y1[None, :])
            out[sl] = ((lo < hi) & (lo < 1.0) & (hi > 0.0)).any(axis=1)
    if len(px):
        ddx = dx[:, None]
        ddy = dy[:, None]
        on = (
            (ddx * py - ddy * px == 0)
            & (ddx * px + ddy * py > 0)
            & (px * px + py * py < ddx * ddx + ddy * ddy)
        )
        out |= on.any(axis=1)
    return out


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
    scene = _Scene(~reach)
    nodes = scene.nodes
    k_nodes = len(nodes)
    sx, sy = source[0] + 0.5, source[1] + 0.5

    cx_all, cy_all = np.nonzero(reach)
    tx = cx_all + 0.5
    ty = cy_all + 0.5
    # Straight from S.
    vis = scene.visible(sx, sy, tx, ty)
    dist[cx_all[vis], cy_all[vis]] = np.hypot(tx[vis] - sx, ty[vis] - sy)

    node_dist = np.full(k_nodes, np.inf)
    node_par = np.full(k_nodes, -1, dtype=np.int64)
    wide = np.zeros(k_nodes, dtype=bool)  # reached by tied paths: expand without the wedge pruning
    if k_nodes:
        nvis = scene.visible(sx, sy, nodes[:, 0], nodes[:, 1])
        node_dist[nvis] = np.hypot(nodes[nvis, 0] - sx, nodes[nvis, 1] - sy)
    settled = np.zeros(k_nodes, dtype=bool)
    heap = [(float(node_dist[i]), int(i)) for i in np.flatnonzero(np.isfinite(node_dist))]
    heapq.heapify(heap)

    # Cells not seen from S are the only ones a bend can improve.
    pend = ~np.isfinite(dist) & reach

    pops = 0
    while heap:
        du, u = heapq.heappop(heap)
        if settled[u] or du > node_dist[u]:
            continue
        settled[u] = True
        pops += 1
        if pops % 32 == 0:
            # Later bends are no nearer than du: cells already within du are final.
            pend &= dist > du
        ux, uy = nodes[u]
        qx, qy = scene.quads[u]
        pu = node_par[u]
        px, py = (sx, sy) if pu < 0 else (nodes[pu, 0], nodes[pu, 1])
        ddx, ddy = ux - px, uy - py
        # Cross products of the incoming direction with the two obstacle edges at u (e1 = (qx, 0),
        # e2 = (0, qy)): a taut path bends at u only if the obstacle is wholly on one side.
        c1 = -ddy * qx
        c2 = ddx * qy
        if wide[u]:
            sigma = 0
        else:
            if c1 * c2 < 0 or (c1 == 0 and c2 == 0):
                continue
            sigma = 1 if c1 + c2 > 0 else -1

        def in_wedge(wx, wy, sigma=sigma, ddx=ddx, ddy=ddy, qx=qx, qy=qy):
            if sigma == 0:
                return np.ones(np.shape(wx), dtype=bool)
            turn = ddx * wy - ddy * wx
            a1 = -wy * qx  # cross(w, e1)
            a2 = wx * qy  # cross(w, e2)
            return (sigma * turn >= 0) & (sigma * a1 >= 0) & (sigma * a2 >= 0)

        # Nodes.
        if k_nodes:
            cand = np.flatnonzero(~settled)
            if len(cand):
                wx = nodes[cand, 0] - ux
                wy = nodes[cand, 1] - uy
                nd = du + np.hypot(wx, wy)
                m = in_wedge(wx, wy) & (nd <= node_dist[cand] * (1 + _TOL) + _TOL)
                if m.any():
                    cand, nd = cand[m], nd[m]
                    ok = scene.visible(ux, uy, nodes[cand, 0], nodes[cand, 1])
                    cand, nd = cand[ok], nd[ok]
                    old = node_dist[cand]
                    fin = np.isfinite(old)
                    slack = _TOL * (1 + np.where(fin, old, 0.0))
                    better = ~fin | (nd < old - slack)
                    tie = fin & ~better & (np.abs(nd - old) <= slack)
                    wide[cand[tie]] = True
                    for i, v in zip(cand[better].tolist(), nd[better].tolist(), strict=True):
                        node_dist[i] = v
                        node_par[i] = u
                        heapq.heappush(heap, (v, i))

        # Cells: restrict to the bounding box of the wedge inside the grid.
        x0, x1, y0, y1 = _wedge_box(ux, uy, sigma, ddx, ddy, qx, qy, cols, rows)
        if x1 <= x0 or y1 <= y0:
            continue
        sub = pend[x0:x1, y0:y1]
        if not sub.any():
            continue
        ci, cj = np.nonzero(sub)
        ci += x0
        cj += y0
        wx = ci + 0.5 - ux
        wy = cj + 0.5 - uy
        nd = du + np.hypot(wx, wy)
        m = in_wedge(wx, wy) & (nd < dist[ci, cj] - _TOL * (1 + du))
        if not m.any():
            continue
        ci, cj, nd = ci[m], cj[m], nd[m]
        ok = scene.visible(ux, uy, ci + 0.5, cj + 0.5)
        ci, cj, nd = ci[ok], cj[ok], nd[ok]
        dist[ci, cj] = nd
        parent[ci, cj] = u

    return GeodesicField(
        dist=dist * d,
        parent=parent,
        nodes=np.stack([ox + nodes[:, 0] * d, oy + nodes[:, 1] * d], axis=1) if k_nodes else np.zeros((0, 2)),
        node_dist=node_dist * d,
    )


def _wedge_box(ux, uy, sigma, ddx, ddy, qx, qy, cols, rows) -> tuple[int, int, int, int]:
    """Cell index box (x0, x1, y0, y1) holding the part of the wedge at u inside the grid."""
    if sigma == 0:
        return 0, cols, 0, rows
    # The wedge is the cone from the continuation d to the obstacle edge met first turning by sigma
    # (e1 = (qx, 0), e2 = (0, qy)). Its part inside the grid rectangle is the convex hull of u, the
    # two rays' exits from the rectangle and the rectangle corners inside the cone.
    ex, ey = (qx, 0.0) if sigma * qx * qy > 0 else (0.0, qy)
    pts = [(ux, uy)]
    for rx, ry in ((ddx, ddy), (ex, ey)):
        t = math.inf
        if rx > 0:
            t = min(t, (cols - ux) / rx)
        elif rx < 0:
            t = min(t, -ux / rx)
        if ry > 0:
            t = min(t, (rows - uy) / ry)
        elif ry < 0:
            t = min(t, -uy / ry)
        if math.isfinite(t):
            pts.append((ux + t * rx, uy + t * ry))
    for cx, cy in ((0, 0), (cols, 0), (0, rows), (cols, rows)):
        wx, wy = cx - ux, cy - uy
        if sigma * (ddx * wy - ddy * wx) >= 0 and sigma * (wx * ey - wy * ex) <= 0:
            pts.append((cx, cy))
    xs = [p[0] for p in pts]
    ys = [p[1] for p in pts]
    x0 = max(int(math.floor(min(xs))) - 1, 0)
    x1 = min(int(math.ceil(max(xs))) + 1, cols)
    y0 = max(int(math.floor(min(ys))) - 1, 0)
    y1 = min(int(math.ceil(max(ys))) + 1, rows)
    return x0, x1, y0, y1
