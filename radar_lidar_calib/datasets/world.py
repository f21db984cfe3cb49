"""A seeded, parametric 3D world for the drive simulator: a road, what lines it, and who moves on it.

Everything stands on the ground plane z = 0 of the world frame (REP 103, ENU-like, m). Objects
are three primitive shapes, each with a kind that sets how LiDAR and radar see it:

- boxes: oriented vertical prisms (buildings, walls, bushes, parked and moving cars, guard rails),
  ``centre`` (x, y), ``yaw``, ``half`` (half length, half width), ``z`` (bottom, top);
- cylinders: vertical (poles, tree trunks, pedestrians), ``centre``, ``radius``, ``z``;
- spheres: tree canopies, ``centre`` (x, y, z), ``radius``.

Moving objects follow the route at a lateral offset (cars in the other lane, pedestrians on the
sidewalk): their centre at time ``t`` (s) is ``route(s0 + speed * t) + offset * normal``.
Scene kinds (:data:`SCENES`) differ in how much structure lines the road, because
registration depends on it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

SCENES = ("street_canyon", "open_campus", "parking_lot", "feature_poor_road")

#: Object kinds, their LiDAR reflectivity (0-1), radar cross-section (relative, linear) and the
#: fraction of radar power that passes through (penetration: returns from behind).
KINDS = ("ground", "building", "wall", "pole", "trunk", "canopy", "bush", "parked_car",
         "moving_car", "pedestrian", "rail")
KIND = {name: i for i, name in enumerate(KINDS)}
LIDAR_REFLECTIVITY = np.array([0.15, 0.5, 0.45, 0.4, 0.3, 0.25, 0.3, 0.6, 0.6, 0.35, 0.7])
RADAR_RCS = np.array([0.0, 1.0, 0.8, 0.5, 0.25, 0.04, 0.08, 1.6, 1.6, 0.06, 0.9])
RADAR_TRANSMISSION = np.array([0.0, 0.03, 0.05, 0.0, 0.2, 0.75, 0.55, 0.05, 0.05, 0.5, 0.3])


@dataclass
class Route:
    """A road centreline sampled every ``spacing`` m of arc length; closed routes wrap around.

    s (M,) m, xy (M, 2) m, heading (M,) rad (unwrapped), curvature (M,) 1/m.
    """

    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    closed: bool = True
    _tree: cKDTree | None = field(default=None, repr=False, compare=False)
    _spline: CubicSpline | None = field(default=None, repr=False, compare=False)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @classmethod
    def through(cls, control_xy, closed: bool = True, spacing: float = 0.25) -> "Route":
        """The smooth (C2 cubic spline) curve through ``control_xy`` (K, 2) m."""
        pts = np.asarray(control_xy, float)
        if closed:
            pts = np.vstack([pts, pts[:1]])
        u = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        spline = CubicSpline(u, pts, bc_type="periodic" if closed else "natural")
        fine = np.linspace(0, u[-1], max(int(u[-1] / spacing) * 4, 16))
        arc = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(spline(fine), axis=0).T))])
        s = np.linspace(0.0, arc[-1], int(np.ceil(arc[-1] / spacing)) + 1)
        uu = np.interp(s, arc, fine)
        d1, d2 = spline(uu, 1), spline(uu, 2)
        heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
        curv = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(d1[:, 0], d1[:, 1]) ** 3
        xy = spline(uu)
        if closed:
            xy[-1] = xy[0]
        return cls(s, xy, heading, curv, closed)

    def _wrap(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, float)
        return np.mod(s, self.length) if self.closed else np.clip(s, 0, self.length)

    def at(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Point (N, 2) m and heading (N,) rad in (-pi, pi] at arc lengths ``s`` (N,) m (C2 in s)."""
        if self._spline is None:
            self._spline = CubicSpline(self.s, self.xy, bc_type="periodic" if self.closed else "natural")
        s = self._wrap(s)
        d1 = self._spline(s, 1)
        return self._spline(s), np.arctan2(d1[..., 1], d1[..., 0])

    def curvature_at(self, s) -> np.ndarray:
        return np.interp(self._wrap(s), self.s, self.curvature)

    def offset(self, s, lateral) -> tuple[np.ndarray, np.ndarray]:
        """Points ``lateral`` m to the left of the centreline at ``s``, and the heading there."""
        xy, h = self.at(s)
        normal = np.stack([-np.sin(h), np.cos(h)], -1)
        return xy + np.asarray(lateral, float)[..., None] * normal, h

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m) from points (N, 2) to the centreline (to its samples, within spacing/2)."""
        if self._tree is None:
            self._tree = cKDTree(self.xy)
        return self._tree.query(np.asarray(xy, float).reshape(-1, 2))[0]


@dataclass
class World:
    """The scene: primitives (see module docstring), the route, and the movers on it."""

    kind: str
    route: Route
    road_half_width: float
    box_centre: np.ndarray
    box_yaw: np.ndarray
    box_half: np.ndarray
    box_z: np.ndarray
    box_kind: np.ndarray
    cyl_centre: np.ndarray
    cyl_radius: np.ndarray
    cyl_z: np.ndarray
    cyl_kind: np.ndarray
    sph_centre: np.ndarray
    sph_radius: np.ndarray
    sph_kind: np.ndarray
    #: per box / cylinder: index into the mover arrays, or -1 for static objects
    box_mover: np.ndarray
    cyl_mover: np.ndarray
    mover_s0: np.ndarray
    mover_speed: np.ndarray
    mover_offset: np.ndarray
    #: ground clutter (relative radar reflectivity of the ground, kerbs included) on a world grid
    clutter: np.ndarray = field(default_factory=lambda: np.zeros((1, 1), np.float32))
    clutter_origin: np.ndarray = field(default_factory=lambda: np.zeros(2))
    clutter_resolution: float = 1.0

    def ground_clutter(self, xy: np.ndarray) -> np.ndarray:
        """Ground clutter at world points (..., 2) m (0 off the grid)."""
        import cv2

        xy = np.asarray(xy, np.float32)
        uv = (xy.reshape(-1, xy.shape[-1] if xy.ndim > 2 else 1, 2) if xy.ndim != 3 else xy)
        uv = (uv - self.clutter_origin.astype(np.float32)) / np.float32(self.clutter_resolution) - np.float32(0.5)
        out = cv2.remap(self.clutter, np.ascontiguousarray(uv[..., 0]), np.ascontiguousarray(uv[..., 1]),
                        cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return out.reshape(xy.shape[:-1])

    @property
    def n_boxes(self) -> int:
        return len(self.box_kind)

    @property
    def n_cylinders(self) -> int:
        return len(self.cyl_kind)

    @property
    def n_primitives(self) -> int:
        return self.n_boxes + self.n_cylinders + len(self.sph_kind)

    @property
    def kinds(self) -> np.ndarray:
        """Kind code of every primitive, in primitive-id order: boxes, cylinders, spheres."""
        return np.concatenate([self.box_kind, self.cyl_kind, self.sph_kind]).astype(int)

    def _mover_pose(self, mover: np.ndarray, t: np.ndarray):
        xy, heading = self.route.offset(self.mover_s0[mover] + self.mover_speed[mover] * t,
                                        self.mover_offset[mover])
        return xy, heading + np.where(self.mover_speed[mover] < 0, np.pi, 0.0)

    def box_pose(self, idx: np.ndarray, t: np.ndarray):
        """Centre (P, 2) and yaw (P,) of boxes ``idx`` at times ``t`` (P,) s."""
        centre, yaw = self.box_centre[idx].copy(), self.box_yaw[idx].copy()
        mover = self.box_mover[idx]
        moving = mover >= 0
        if moving.any():
            centre[moving], yaw[moving] = self._mover_pose(mover[moving], np.broadcast_to(t, idx.shape)[moving])
        return centre, yaw

    def cylinder_centre(self, idx: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Centre (P, 2) of cylinders ``idx`` at times ``t`` (P,) s."""
        centre = self.cyl_centre[idx].copy()
        mover = self.cyl_mover[idx]
        moving = mover >= 0
        if moving.any():
            centre[moving] = self._mover_pose(mover[moving], np.broadcast_to(t, idx.shape)[moving])[0]
        return centre

    def bounds(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bounding circles of every primitive at time ``t``: centre (N, 2), radius (N,), speed (N,) m/s."""
        bi, ci = np.arange(self.n_boxes), np.arange(self.n_cylinders)
        centre = np.vstack([self.box_pose(bi, np.full(len(bi), t))[0],
                            self.cylinder_centre(ci, np.full(len(ci), t)), self.sph_centre[:, :2]])
        radius = np.concatenate([np.hypot(*self.box_half.T), self.cyl_radius, self.sph_radius])
        # fastest any point of a mover goes: off the centreline on a curve its centre is faster by
        # (1 + kappa |offset|), and its footprint turns at speed * kappa
        kappa = float(np.abs(self.route.curvature).max()) if len(self.route.curvature) else 0.0
        speed = np.zeros(self.n_primitives)
        for offset, movers in ((0, self.box_mover), (self.n_boxes, self.cyl_mover)):
            moving = np.nonzero(movers >= 0)[0]
            m = movers[moving]
            v = np.abs(self.mover_speed[m])
            speed[offset + moving] = v * (1 + kappa * np.abs(self.mover_offset[m])) + v * kappa * radius[offset + moving]
        return centre, radius, speed

    def footprint_distance(self, xy: np.ndarray, t) -> np.ndarray:
        """Distance (m) from world points (N, 2) at times ``t`` (N,) s to the nearest object footprint
        (outline of a box, cylinder or canopy seen from above); the ground does not count."""
        xy = np.asarray(xy, float)
        n = len(xy)
        t = np.broadcast_to(np.asarray(t, float), (n,))
        best = np.full(n, np.inf)
        for j in range(self.n_boxes):
            c, yaw = self.box_pose(np.full(n, j), t)
            rel = xy - c
            cs, sn = np.cos(yaw), np.sin(yaw)
            local = np.stack([cs * rel[:, 0] + sn * rel[:, 1], -sn * rel[:, 0] + cs * rel[:, 1]], 1)
            best = np.minimum(best, np.abs(_box_sdf(local, self.box_half[j])))
        centres = [(self.cylinder_centre(np.full(n, j), t), self.cyl_radius[j]) for j in range(self.n_cylinders)]
        centres += [(self.sph_centre[j, :2], self.sph_radius[j]) for j in range(len(self.sph_kind))]
        for c, r in centres:
            best = np.minimum(best, np.abs(np.hypot(*(xy - c).T) - r))
        return best

    def surface_distance(self, xyz: np.ndarray, t) -> np.ndarray:
        """Distance (m) from world points (N, 3) at times ``t`` (N,) s to the nearest surface.

        An independent check of the ray caster: exact distance fields of every shape and of
        the ground, minimised over the world.
        """
        xyz = np.asarray(xyz, float)
        n = len(xyz)
        t = np.broadcast_to(np.asarray(t, float), (n,))
        best = np.abs(xyz[:, 2])
        for j in range(self.n_boxes):
            c, yaw = self.box_pose(np.full(n, j), t)
            rel = xyz[:, :2] - c
            cs, sn = np.cos(yaw), np.sin(yaw)
            local = np.stack([cs * rel[:, 0] + sn * rel[:, 1], -sn * rel[:, 0] + cs * rel[:, 1],
                              xyz[:, 2] - self.box_z[j].mean()], 1)
            half = np.array([*self.box_half[j], (self.box_z[j, 1] - self.box_z[j, 0]) / 2])
            best = np.minimum(best, np.abs(_box_sdf(local, half)))
        for j in range(self.n_cylinders):
            c = self.cylinder_centre(np.full(n, j), t)
            radial = np.hypot(*(xyz[:, :2] - c).T) - self.cyl_radius[j]
            z0, z1 = self.cyl_z[j]
            axial = np.abs(xyz[:, 2] - (z0 + z1) / 2) - (z1 - z0) / 2
            inside = np.minimum(np.maximum(radial, axial), 0)
            outside = np.hypot(np.maximum(radial, 0), np.maximum(axial, 0))
            best = np.minimum(best, np.abs(inside + outside))
        for j in range(len(self.sph_kind)):
            best = np.minimum(best, np.abs(np.linalg.norm(xyz - self.sph_centre[j], axis=1) - self.sph_radius[j]))
        return best


def _box_sdf(local: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(local) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


# --------------------------------------------------------------------------- scene generation


class _Builder:
    """Collects primitives while a scene is generated; keeps static objects off the road."""

    def __init__(self, route: Route, road_half_width: float, rng: np.random.Generator):
        self.route, self.road, self.rng = route, road_half_width, rng
        self.boxes, self.cyls, self.sphs, self.movers = [], [], [], []

    def clear_of_road(self, xy, radius, margin=0.3) -> np.ndarray:
        return self.route.distance(xy) > self.road + radius + margin

    def _box_clear(self, centre, yaw, half) -> np.ndarray:
        """Whether each box footprint (sampled every <= 1 m along its edges) keeps off the road."""
        u = np.linspace(-1, 1, 9)
        edge = np.concatenate([np.column_stack([u, np.full(9, s)]) for s in (-1, 1)]
                              + [np.column_stack([np.full(9, s), u]) for s in (-1, 1)])
        keep = np.empty(len(centre), bool)
        for i in range(len(centre)):
            steps = max(1, int(np.ceil(2 * half[i].max() / 8)))
            uu = np.linspace(-1, 1, 8 * steps + 1)
            pts = np.concatenate([edge, np.column_stack([uu, np.full_like(uu, -1)]), np.column_stack([uu, np.ones_like(uu)]),
                                  np.column_stack([np.full_like(uu, -1), uu]), np.column_stack([np.ones_like(uu), uu])])
            local = pts * half[i]
            c, s = np.cos(yaw[i]), np.sin(yaw[i])
            world = centre[i] + np.einsum("nk,kj->nj", local, np.array([[c, s], [-s, c]]))
            keep[i] = self.route.distance(world).min() > self.road + 0.3
        return keep

    def box(self, centre, yaw, half, z, kind, mover=-1, check=True):
        centre, half = np.atleast_2d(centre), np.atleast_2d(half)
        yaw, n = np.broadcast_to(yaw, len(centre)), len(centre)
        half = np.broadcast_to(half, (n, 2))
        keep = self._box_clear(centre, yaw, half) if check else np.ones(n, bool)
        z = np.broadcast_to(np.asarray(z, float), (n, 2))
        for i in np.nonzero(keep)[0]:
            self.boxes.append((*centre[i], yaw[i], *half[i], *z[i], KIND[kind], mover))
        return keep

    def cylinder(self, centre, radius, z, kind, mover=-1, check=True):
        centre = np.atleast_2d(centre)
        n = len(centre)
        radius = np.broadcast_to(radius, n)
        z = np.broadcast_to(np.asarray(z, float), (n, 2))
        keep = self.clear_of_road(centre, radius) if check else np.ones(n, bool)
        for i in np.nonzero(keep)[0]:
            self.cyls.append((*centre[i], radius[i], *z[i], KIND[kind], mover))
        return keep

    def trees(self, centre):
        """Trunks with canopies: a 2.5-4.5 m trunk under a 1.5-3.5 m sphere."""
        centre = np.atleast_2d(centre)
        n = len(centre)
        canopy = self.rng.uniform(1.5, 3.5, n)
        trunk_h = self.rng.uniform(2.5, 4.5, n)
        keep = self.clear_of_road(centre, canopy)
        for i in np.nonzero(keep)[0]:
            self.cyls.append((*centre[i], self.rng.uniform(0.15, 0.35), 0.0, trunk_h[i] + 0.5 * canopy[i],
                              KIND["trunk"], -1))
            self.sphs.append((*centre[i], trunk_h[i] + 0.7 * canopy[i], canopy[i], KIND["canopy"]))

    def along(self, spacing, lateral, jitter=0.0):
        """Stations every ``spacing`` (m, or a (lo, hi) range) along the route at ``lateral`` m."""
        lo, hi = (spacing, spacing) if np.isscalar(spacing) else spacing
        steps = self.rng.uniform(lo, hi, int(self.route.length / lo) + 2)
        s = np.cumsum(steps)
        s = s[s < self.route.length - (0 if not self.route.closed else lo / 2)]
        lat = np.broadcast_to(np.asarray(lateral, float), s.shape) + self.rng.normal(0, jitter, s.shape) \
            if jitter else np.broadcast_to(np.asarray(lateral, float), s.shape)
        xy, h = self.route.offset(s, lat)
        return s, xy, h

    def mover(self, s0, speed, lateral):
        self.movers.append((s0, speed, lateral))
        return len(self.movers) - 1

    def traffic(self, n_cars, n_people, lane, sidewalk):
        """Cars in the lane ``lane`` m left of the ego vehicle (both directions), pedestrians on both sidewalks."""
        L = self.route.length
        for _ in range(n_cars):
            speed = self.rng.uniform(5, 12) * self.rng.choice([-1, 1])
            m = self.mover(self.rng.uniform(0, L), speed, lane)
            self.box([0, 0], 0, [2.3, 0.9], [0.0, 1.5], "moving_car", mover=m, check=False)
        for _ in range(n_people):
            side = self.rng.choice([-1, 1])
            m = self.mover(self.rng.uniform(0, L), self.rng.uniform(0.8, 1.6) * self.rng.choice([-1, 1]),
                           side * (sidewalk + self.rng.uniform(-0.8, 0.8)))
            self.cylinder([0, 0], 0.25, [0.0, self.rng.uniform(1.5, 1.9)], "pedestrian", mover=m, check=False)

    def build(self, kind) -> World:
        b = np.array(self.boxes, float).reshape(-1, 9)
        c = np.array(self.cyls, float).reshape(-1, 7)
        s = np.array(self.sphs, float).reshape(-1, 5)
        m = np.array(self.movers, float).reshape(-1, 3)
        clutter, origin = self.clutter_map(1.0)
        return World(kind, self.route, self.road,
                     b[:, 0:2], b[:, 2], b[:, 3:5], b[:, 5:7], b[:, 7].astype(int),
                     c[:, 0:2], c[:, 2], c[:, 3:5], c[:, 5].astype(int),
                     s[:, 0:3], s[:, 3], s[:, 4].astype(int),
                     b[:, 8].astype(int), c[:, 6].astype(int), m[:, 0], m[:, 1], m[:, 2],
                     clutter, origin, 1.0)

    def route_distance_grid(self, lo, rows, cols, res) -> np.ndarray:
        """Distance (m) from each cell centre of a grid to the route (OpenCV distance transform)."""
        import cv2

        mask = np.full((rows, cols), 255, np.uint8)
        pix = np.round((self.route.xy - lo) / res - 0.5).astype(np.int32)
        cv2.polylines(mask, [pix.reshape(-1, 1, 2)], self.route.closed, 0, 1)
        return cv2.distanceTransform(mask, cv2.DIST_L2, 5) * res

    def background(self, count: int, setback: float, depth: float, height=(6.0, 25.0)):
        """``count`` buildings scattered ``setback`` to ``setback + depth`` m from the road, any side."""
        s = self.rng.uniform(0, self.route.length, count)
        lateral = self.rng.choice([-1, 1], count) * self.rng.uniform(setback, setback + depth, count)
        xy, h = self.route.offset(s, lateral)
        half = np.column_stack([self.rng.uniform(5, 25, count), self.rng.uniform(5, 15, count)])
        self.box(xy, h + self.rng.uniform(-0.5, 0.5, count), half,
                 np.column_stack([np.zeros(count), self.rng.uniform(*height, count)]), "building")
        s = self.rng.uniform(0, self.route.length, count * 2)
        lateral = self.rng.choice([-1, 1], count * 2) * self.rng.uniform(setback, setback + depth, count * 2)
        self.trees(self.route.offset(s, lateral)[0])

    def clutter_map(self, res: float, margin: float = 220.0):
        """Ground clutter on a ``res`` m grid around the route: log-normal texture (grass, gravel),
        dimmer on the road, bright kerbs at its edges."""
        from scipy.ndimage import gaussian_filter

        lo = self.route.xy.min(axis=0) - margin
        hi = self.route.xy.max(axis=0) + margin
        cols, rows = np.ceil((hi - lo) / res).astype(int)
        texture = gaussian_filter(self.rng.normal(0, 1, (rows, cols)), 1.0)
        patches = gaussian_filter(self.rng.normal(0, 1, (rows // 8 + 1, cols // 8 + 1)), 1.0)
        patches = np.kron(patches, np.ones((8, 8)))[:rows, :cols]
        clutter = np.exp(2.5 * texture + 1.5 * patches - 2.0)
        dist = self.route_distance_grid(lo, rows, cols, res)
        clutter = np.where(dist < self.road, 0.1 * clutter, clutter)
        clutter += 3.0 * np.exp(-0.5 * ((dist - self.road) / (0.4 * res)) ** 2)
        return clutter.astype(np.float32), lo


def _rounded_rectangle(half_x, half_y, radius, spacing=4.0) -> np.ndarray:
    """Control points (m) of a rectangle loop with quarter-circle corners, counter-clockwise."""
    hx, hy = half_x - radius, half_y - radius
    pts = []
    corners = (((hx, hy), 0.0), ((-hx, hy), np.pi / 2), ((-hx, -hy), np.pi), ((hx, -hy), 1.5 * np.pi))
    starts = np.array([[-hx, hy + radius], [-hx - radius, -hy], [hx, -hy - radius], [hx + radius, hy]])
    for i, ((cx, cy), a0) in enumerate(corners):
        arc = np.linspace(a0, a0 + np.pi / 2, max(3, int(np.pi / 2 * radius / spacing) + 1))
        pts.append(np.column_stack([cx + radius * np.cos(arc), cy + radius * np.sin(arc)]))
        nxt, end = starts[i], pts[-1][-1]
        n = max(1, int(np.hypot(*(nxt - end)) / spacing))
        pts.append(end + (nxt - end) * np.linspace(0, 1, n + 1)[1:-1, None])
    return np.vstack(pts)


def _wobbly_loop(rng, half_x, half_y, amplitude, n=64) -> np.ndarray:
    """Control points (m) of an ellipse whose radius varies smoothly by up to ``amplitude`` (fraction)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = 1 + sum(rng.uniform(-amplitude, amplitude) * np.cos(k * a + rng.uniform(0, 2 * np.pi)) / k
                for k in (2, 3, 4))
    return np.column_stack([half_x * r * np.cos(a), half_y * r * np.sin(a)])


def _facades(b: _Builder, lateral_sign, setback, depth, length, height, gap_prob):
    """Buildings along one side of the road: fronts ``setback`` m from the centreline."""
    s, xy, h = b.along(length, lateral_sign * (setback + depth[1] / 2))
    keep = b.rng.uniform(size=len(s)) > gap_prob
    n = int(keep.sum())
    half = np.stack([b.rng.uniform(length[0], length[1], n) * 0.45, np.full(n, depth[1] / 2)], 1)
    b.box(xy[keep], h[keep] + b.rng.normal(0, 0.03, n), half,
          np.stack([np.zeros(n), b.rng.uniform(*height, n)], 1), "building")


def make_world(kind: str = "street_canyon", seed: int = 0) -> World:
    """A world of scene ``kind`` (one of :data:`SCENES`), the same for the same seed."""
    if kind not in SCENES:
        raise ValueError(f"scene {kind!r} is not one of {SCENES}")
    rng = np.random.default_rng([seed, SCENES.index(kind)])
    if kind == "street_canyon":
        route = Route.through(_rounded_rectangle(130, 80, 15))
        b = _Builder(route, 7.0, rng)
        for side in (-1, 1):
            _facades(b, side, rng.uniform(11, 14), (10, 20), (15, 40), (8, 30), 0.12)
            s, xy, h = b.along((8, 20), side * 9.0, jitter=0.2)
            b.cylinder(xy, 0.15, [0.0, 7.0], "pole")
            s, xy, h = b.along((10, 25), side * 10.0, jitter=0.3)
            b.trees(xy)
            s, xy, h = b.along((5.5, 12), side * 8.2)
            take = rng.uniform(size=len(s)) < 0.45
            b.box(xy[take], h[take], [2.3, 0.9], [0.0, 1.5], "parked_car")
        b.background(120, 35.0, 120.0)
        b.traffic(8, 24, 3.5, 9.5)
    elif kind == "open_campus":
        route = Route.through(_wobbly_loop(rng, 160, 110, 0.15))
        b = _Builder(route, 6.0, rng)
        for side in (-1, 1):
            s, xy, h = b.along((35, 80), side * rng.uniform(25, 45))
            n = len(s)
            b.box(xy, h + rng.uniform(-0.4, 0.4, n), np.stack([rng.uniform(8, 30, n), rng.uniform(6, 15, n)], 1),
                  np.stack([np.zeros(n), rng.uniform(6, 20, n)], 1), "building")
            s, xy, h = b.along((6, 14), side * rng.uniform(8, 14), jitter=1.5)
            b.trees(xy)
            s, xy, h = b.along((15, 40), side * 7.5)
            b.cylinder(xy, 0.12, [0.0, 5.0], "pole")
            s, xy, h = b.along((5, 12), side * 9.0, jitter=0.5)
            n = len(s)
            b.box(xy, h, np.stack([rng.uniform(0.5, 1.5, n), rng.uniform(0.4, 0.9, n)], 1),
                  np.stack([np.zeros(n), rng.uniform(0.5, 1.3, n)], 1), "bush")
        b.background(40, 50.0, 150.0, (5.0, 15.0))
        b.traffic(4, 30, 3.0, 8.0)
    elif kind == "parking_lot":
        route = Route.through(_rounded_rectangle(90, 60, 12))
        b = _Builder(route, 5.0, rng)
        for row_x in np.arange(-70, 71, 4.8):  # rows of parked cars inside the loop
            for row_y in (-35, -22, -9, 4, 17, 30):
                if rng.uniform() < 0.7:
                    b.box([row_x, row_y], np.pi / 2 + rng.normal(0, 0.04), [2.3, 0.9], [0.0, 1.5], "parked_car")
        for px in np.arange(-60, 61, 30):
            b.cylinder(np.array([[px, -15.5], [px, 10.5]]), 0.2, [0.0, 9.0], "pole")
        for side in (1,):
            _facades(b, side, rng.uniform(20, 30), (15, 25), (25, 60), (6, 15), 0.3)
        s, xy, h = b.along((4.8, 5.5), 7.5)
        take = rng.uniform(size=len(s)) < 0.5
        b.box(xy[take], h[take] + np.pi / 2, [2.3, 0.9], [0.0, 1.5], "parked_car")
        b.background(30, 40.0, 100.0, (5.0, 12.0))
        b.traffic(3, 15, 2.5, 6.5)
    else:  # feature_poor_road: a long country road, sparse poles and a guard rail
        route = Route.through(_wobbly_loop(rng, 600, 350, 0.08))
        b = _Builder(route, 6.0, rng)
        for side in (-1, 1):
            s, xy, h = b.along((40, 60), side * 8.0)
            b.cylinder(xy, 0.12, [0.0, 8.0], "pole")
            s, xy, h = b.along((30, 120), side * rng.uniform(30, 70), jitter=10.0)
            b.trees(xy[rng.uniform(size=len(s)) < 0.5])
        s, xy, h = b.along(4.0, -7.2)
        seg = (np.floor(s / 200) % 2 == 0)  # rails on alternate 200 m stretches
        b.box(xy[seg], h[seg], [2.0, 0.05], [0.3, 0.8], "rail", check=False)
        b.traffic(3, 0, 3.0, 8.0)
    return b.build(kind)


def custom_world(route: Route, boxes=(), cylinders=(), spheres=(), road_half_width: float = 3.0,
                 kind: str = "custom") -> World:
    """A world of given objects along ``route`` (for tests and experiments), no road check.

    boxes: (cx, cy, yaw, half_length, half_width, z0, z1, kind name); cylinders: (cx, cy, radius,
    z0, z1, kind name); spheres: (cx, cy, cz, radius, kind name).
    """
    b = _Builder(route, road_half_width, np.random.default_rng(0))
    for cx, cy, yaw, hl, hw, z0, z1, name in boxes:
        b.box([cx, cy], yaw, [hl, hw], [z0, z1], name, check=False)
    for cx, cy, r, z0, z1, name in cylinders:
        b.cylinder([cx, cy], r, [z0, z1], name, check=False)
    for cx, cy, cz, r, name in spheres:
        b.sphs.append((cx, cy, cz, r, KIND[name]))
    return b.build(kind)
