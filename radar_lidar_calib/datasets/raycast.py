"""Ray casting into a :class:`~.world.World`, vectorised over rays and candidate primitives.

Rays are culled per angular sector: from a viewpoint V (the sensor in the middle of its sweep)
each primitive's bounding circle, grown by how far the sensor and the object move during the
sweep, covers a range of sectors; a ray from origin O (within ``travel`` m of V) can only hit
primitives whose grown circle covers the sector of its horizontal direction (the parallel ray
through V passes within ``travel`` of the hit point). Each ray is then intersected exactly with
its candidates, every object at the ray's own time. Primitive ids: boxes, then cylinders, then
spheres (:attr:`World.kinds`); the ground is :data:`GROUND`.
"""
from __future__ import annotations

import numpy as np

from .world import KIND, World

GROUND = -1
N_SECTORS = 1440


def candidate_pairs(world: World, view: np.ndarray, t_mid: float, half_span: float, travel: float,
                    headings: np.ndarray, max_range: float,
                    occlusion: tuple[float, float] | None = None,
                    stop: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(ray index, primitive id) pairs that may intersect, for rays of horizontal ``headings`` (N,) rad.

    ``view`` (2,) m: the viewpoint; ``travel`` m: how far ray origins lie from it at most;
    ``half_span`` s: how far ray times lie from ``t_mid`` at most. ``occlusion`` = (sensor z m,
    tan of the highest ray elevation): primitives wholly behind a static building that fills
    a sector up past the highest ray are dropped (a first-hit caster needs no more). ``stop``
    (N,) m: each ray's range is known to end there (the ground), so farther primitives are dropped.
    """
    centre, radius, speed = world.bounds(t_mid)
    grown = radius + speed * half_span + travel
    rel = centre - view
    dist = np.hypot(rel[:, 0], rel[:, 1])
    near = dist - grown < max_range
    ids = np.nonzero(near)[0]
    width = 2 * np.pi / N_SECTORS
    with np.errstate(invalid="ignore"):
        half = np.where(dist[ids] > grown[ids], np.arcsin(np.minimum(grown[ids] / np.maximum(dist[ids], 1e-9), 1)),
                        np.pi)
    phi = np.arctan2(rel[ids, 1], rel[ids, 0])
    start, end = phi - half, phi + half
    boxes = np.nonzero((ids < world.n_boxes) & (speed[ids] == 0))[0]
    if len(boxes):  # static long boxes (facades, rails): their corners' angles, far tighter than a circle
        b = ids[boxes]
        g = (grown - radius)[b]
        box_start, box_end, inside = _box_interval(world, b, view, t_mid, g)
        start[boxes] = np.where(inside, start[boxes], box_start)
        end[boxes] = np.where(inside, end[boxes], box_end)
    lo = np.floor((start + np.pi) / width).astype(int)
    hi = np.floor((end + np.pi) / width).astype(int)
    count = np.minimum(hi - lo + 1, N_SECTORS)
    prim = np.repeat(ids, count)
    sector = np.mod(np.repeat(lo, count) + _ranks(count), N_SECTORS)
    if occlusion is not None:
        block = _blocking_distance(world, view, travel, ids, dist[ids], grown[ids], *occlusion)
        near_d = (dist - grown)[prim]
        keep = near_d <= block[sector] + 2 * travel
        prim, sector = prim[keep], sector[keep]
    order = np.argsort(sector, kind="stable")
    prim = prim[order]
    starts = np.searchsorted(sector[order], np.arange(N_SECTORS + 1))
    ray_sector = np.mod(np.floor((np.asarray(headings) + np.pi) / width).astype(int), N_SECTORS)
    per_ray = starts[ray_sector + 1] - starts[ray_sector]
    rays = np.repeat(np.arange(len(ray_sector)), per_ray)
    prim = prim[np.repeat(starts[ray_sector], per_ray) + _ranks(per_ray)]
    if stop is not None:  # rays already stopped nearer (by the ground) need no candidates beyond
        near = np.full(world.n_primitives, np.inf)
        near[ids] = dist[ids] - grown[ids] - travel
        keep = near[prim] <= stop[rays]
        rays, prim = rays[keep], prim[keep]
    return rays, prim


def _box_corners(world: World, boxes, centre, yaw, grow=0.0) -> np.ndarray:
    """Footprint corners (P, 4, 2) of boxes grown by ``grow`` m on every side."""
    c, s = np.cos(yaw), np.sin(yaw)
    hx = world.box_half[boxes, 0] + grow
    hy = world.box_half[boxes, 1] + grow
    out = []
    for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        lx, ly = sx * hx, sy * hy
        out.append(centre + np.column_stack([c * lx - s * ly, s * lx + c * ly]))
    return np.stack(out, 1)


def _angular_extent(corners: np.ndarray, centre: np.ndarray, view) -> tuple[np.ndarray, np.ndarray]:
    """Angles (rad) of the extreme corners of convex footprints seen from ``view``."""
    centre_dir = np.arctan2(centre[:, 1] - view[1], centre[:, 0] - view[0])
    rel = corners - view
    delta = np.angle(np.exp(1j * (np.arctan2(rel[..., 1], rel[..., 0]) - centre_dir[:, None])))
    return centre_dir + delta.min(1), centre_dir + delta.max(1)


def _box_interval(world: World, boxes, view, t_mid, grow):
    """Angular interval of each box (grown by ``grow`` m) at ``t_mid``; inside = view within it."""
    centre, yaw = world.box_pose(boxes, np.full(len(boxes), t_mid))
    corners = _box_corners(world, boxes, centre, yaw, grow)
    c, s = np.cos(yaw), np.sin(yaw)
    rx, ry = view[0] - centre[:, 0], view[1] - centre[:, 1]
    inside = (np.abs(c * rx + s * ry) <= world.box_half[boxes, 0] + grow + 1e-6) & \
             (np.abs(-s * rx + c * ry) <= world.box_half[boxes, 1] + grow + 1e-6)
    start, end = _angular_extent(corners, centre, view)
    return start, end, inside


def _blocking_distance(world: World, view, travel, ids, dist, grown, sensor_z, tan_up) -> np.ndarray:
    """Per sector, the far distance (m) of the nearest static building whose footprint spans the
    whole sector (convex: every direction between its extreme corners hits it) and rises above
    the highest ray there; inf where none."""
    block = np.full(N_SECTORS, np.inf)
    boxes = ids[ids < world.n_boxes]
    sel = np.isin(ids, boxes)
    static = (world.box_mover[boxes] < 0) & np.isin(world.box_kind[boxes], (KIND["building"], KIND["wall"]))
    boxes, d = boxes[static], dist[sel][static]
    if not len(boxes):
        return block
    radius = np.hypot(*world.box_half[boxes].T)
    far = d + radius
    tall = world.box_z[boxes, 1] >= sensor_z + (far + travel) * tan_up
    outside = d - radius > travel + 0.5
    boxes, d, radius, far = boxes[tall & outside], d[tall & outside], radius[tall & outside], far[tall & outside]
    if not len(boxes):
        return block
    start, end = _angular_extent(_box_corners(world, boxes, world.box_centre[boxes], world.box_yaw[boxes]),
                                 world.box_centre[boxes], view)
    margin = np.arcsin(np.minimum(1.0, travel / (d - radius)))
    start, end = start + margin, end - margin
    width = 2 * np.pi / N_SECTORS
    lo = np.ceil((start + np.pi) / width).astype(int)
    hi = np.floor((end + np.pi) / width).astype(int) - 1
    count = np.maximum(hi - lo + 1, 0)
    sectors = np.mod(np.repeat(lo, count) + _ranks(count), N_SECTORS)
    np.minimum.at(block, sectors, np.repeat(far, count))
    return block


def _ranks(counts: np.ndarray) -> np.ndarray:
    """0..c-1 for each count c, concatenated."""
    total = int(counts.sum())
    return np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)


def _slab(q, e, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - q) / e, (hi - q) / e
    inside = (q >= lo) & (q <= hi)
    flat = e == 0
    tmin = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    return tmin, tmax


def intersect(world: World, prim: np.ndarray, origin: np.ndarray, direction: np.ndarray, times: np.ndarray,
              use_z: bool = True) -> np.ndarray:
    """Entry distance (m along ``direction``) of each ray into primitive ``prim``, inf when it misses.

    origin, direction (P, 3) (unit directions), times (P,) s. ``use_z`` False intersects the
    primitives' footprints only (for a radar's fan beam; the caller checks heights).
    """
    t_hit = np.full(len(prim), np.inf)
    nb, nc = world.n_boxes, world.n_cylinders
    sel = np.nonzero(prim < nb)[0]
    if len(sel):
        idx = prim[sel]
        centre, yaw = world.box_pose(idx, times[sel])
        o, d = origin[sel], direction[sel]
        cs, sn = np.cos(yaw), np.sin(yaw)
        rx, ry = o[:, 0] - centre[:, 0], o[:, 1] - centre[:, 1]
        half = world.box_half[idx]
        a0, a1 = _slab(cs * rx + sn * ry, cs * d[:, 0] + sn * d[:, 1], -half[:, 0], half[:, 0])
        b0, b1 = _slab(-sn * rx + cs * ry, -sn * d[:, 0] + cs * d[:, 1], -half[:, 1], half[:, 1])
        t_in, t_out = np.maximum(a0, b0), np.minimum(a1, b1)
        if use_z:
            z0, z1 = _slab(o[:, 2], d[:, 2], world.box_z[idx, 0], world.box_z[idx, 1])
            t_in, t_out = np.maximum(t_in, z0), np.minimum(t_out, z1)
        t_hit[sel] = np.where((t_in <= t_out) & (t_in > 0), t_in, np.inf)
    sel = np.nonzero((prim >= nb) & (prim < nb + nc))[0]
    if len(sel):
        idx = prim[sel] - nb
        o, d = origin[sel], direction[sel]
        rel = o[:, :2] - world.cylinder_centre(idx, times[sel])
        r = world.cyl_radius[idx]
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = rel[:, 0] * d[:, 0] + rel[:, 1] * d[:, 1]
        c = rel[:, 0] ** 2 + rel[:, 1] ** 2 - r ** 2
        disc = b * b - a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            side = (-b - np.sqrt(disc)) / a
        side = np.where((disc >= 0) & (side > 0), side, np.inf)
        if use_z:
            z0, z1 = world.cyl_z[idx, 0], world.cyl_z[idx, 1]
            zs = o[:, 2] + side * d[:, 2]
            side = np.where((zs >= z0) & (zs <= z1), side, np.inf)
            with np.errstate(divide="ignore", invalid="ignore"):
                cap_z = np.where(d[:, 2] < 0, z1, z0)
                cap = (cap_z - o[:, 2]) / d[:, 2]
            outside_slab = np.where(d[:, 2] < 0, o[:, 2] > z1, o[:, 2] < z0)
            hx, hy = rel[:, 0] + cap * d[:, 0], rel[:, 1] + cap * d[:, 1]
            cap = np.where(outside_slab & (cap > 0) & (hx * hx + hy * hy <= r * r), cap, np.inf)
            side = np.minimum(side, cap)
        t_hit[sel] = side
    sel = np.nonzero(prim >= nb + nc)[0]
    if len(sel):
        idx = prim[sel] - nb - nc
        o, d = origin[sel], direction[sel]
        rel = o - world.sph_centre[idx]
        if not use_z:
            rel = rel * np.array([1.0, 1.0, 0.0])
        b = np.einsum("ij,ij->i", rel, d)
        c = np.einsum("ij,ij->i", rel, rel) - world.sph_radius[idx] ** 2
        a = np.einsum("ij,ij->i", d, d)
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / a
        t_hit[sel] = np.where((disc >= 0) & (t > 0), t, np.inf)
    return t_hit


def _sweep_bounds(origin: np.ndarray, times: np.ndarray):
    """Viewpoint (2,) m, middle time s, half time span s and how far (m) ray origins lie from the
    viewpoint: what :func:`candidate_pairs` grows its bounds by."""
    if not len(origin):
        return np.zeros(2), 0.0, 0.0, 0.0
    view = origin[:, :2].mean(axis=0)
    t_mid = float((times.min() + times.max()) / 2)
    return view, t_mid, float(times.max() - t_mid), float(np.hypot(*(origin[:, :2] - view).T).max())


def first_hits(world: World, origin: np.ndarray, direction: np.ndarray, times: np.ndarray,
               max_range: float, cull_occluded: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Range (m) and primitive id of each ray's first hit, ground included; inf / -2 when none.

    origin, direction (N, 3) world frame (unit directions), times (N,) s.
    """
    n = len(origin)
    view, t_mid, half_span, travel = _sweep_bounds(origin, times)
    occlusion = None
    if cull_occluded and n:
        horizontal = np.hypot(direction[:, 0], direction[:, 1])
        occlusion = (float(origin[:, 2].max()), float((direction[:, 2] / np.maximum(horizontal, 1e-9)).max()))
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = np.where(direction[:, 2] < 0, -origin[:, 2] / direction[:, 2], np.inf)
    rays, prim = candidate_pairs(world, view, t_mid, half_span, travel,
                                 np.arctan2(direction[:, 1], direction[:, 0]), max_range, occlusion,
                                 stop=np.minimum(ground, max_range))
    best = np.full(n, np.inf)
    best_id = np.full(n, -2)
    if len(rays):
        t = intersect(world, prim, origin[rays], direction[rays], times[rays])
        starts = np.flatnonzero(np.r_[True, rays[1:] != rays[:-1]])
        group_min = np.minimum.reduceat(t, starts)
        owner = rays[starts]
        best[owner] = group_min
        is_min = t == np.repeat(group_min, np.diff(np.r_[starts, len(t)]))
        best_id[owner] = np.maximum.reduceat(np.where(is_min & np.isfinite(t), prim, -2), starts)
    use_ground = ground < best
    best = np.where(use_ground, ground, best)
    best_id = np.where(use_ground, GROUND, best_id)
    far = best > max_range
    return np.where(far, np.inf, best), np.where(far, -2, best_id)


def all_hits_2d(world: World, origin: np.ndarray, direction: np.ndarray, times: np.ndarray,
                max_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every footprint each horizontal ray enters: (ray index, range m, primitive id), sorted by ray then range."""
    view, t_mid, half_span, travel = _sweep_bounds(origin, times)
    rays, prim = candidate_pairs(world, view, t_mid, half_span, travel,
                                 np.arctan2(direction[:, 1], direction[:, 0]), max_range)
    t = intersect(world, prim, origin[rays], direction[rays], times[rays], use_z=False)
    keep = t < max_range
    rays, t, prim = rays[keep], t[keep], prim[keep]
    order = np.lexsort((t, rays))
    return rays[order], t[order], prim[order]
