"""Antipodal parallel-jaw grasp planning from an object's pose and mesh (pure numpy, deterministic).

What it plans
-------------
The YCBGrasp hand has four degrees of freedom (TCP x, y, z and yaw about the world z axis),
so every grasp is a *top-down approach with a horizontal closing axis*: the open fingers
descend vertically, then close along the jaw axis ``a = (-sin yaw, cos yaw, 0)``. Tilted
("angled") approaches cannot be executed by this hand and are not generated. The closing
axis can still act at any height, so tall objects are pinched from the side near their top,
flat ones with the fingertips just above the table, and a bowl by its rim (one finger
inside the bowl) or across its whole body.

How
---
The mesh vertices plus area-uniform surface samples (model frame, voxel-downsampled to
``PlannerConfig.voxel``, with outward normals; see :func:`point_model`) are moved to
the world (= table) frame with ``T_world_cam @ T_cam_obj``. For every jaw yaw (a grid over
180 degrees), every offset ``beta`` of the fingers along the pad-width direction
``b = (cos yaw, sin yaw, 0)`` and every fingertip height, the points inside the fingers'
band are projected on the jaw axis:

* points above the fingertips form *occupied intervals* along the axis (where a descending
  finger would collide); a grasp closes on a run of consecutive intervals of the target
  with room for a finger (plus clearance) on both sides and no other object inside;
* the contacts are the extreme target points inside the *pad* volume (pad height and width),
  so the **width** is measured on the mesh cross-section at the pad height, not the bbox;
  the TCP is centred between them so both pads touch at the same time;
* the run is rejected where the finger body above the pad would touch before the pad, where
  a contact patch sits on the pad's top or bottom edge, where the palm would hit anything,
  where the opening would exceed the stroke, or where another object's points lie inside the
  swept fingers. When nothing is left, :class:`NoGraspError` gives the counts per reason and
  names other objects that overlap the target's top-view footprint (lying on or under it).

Scores (higher is better; :class:`ScoreWeights`) reward a narrow width, a grasp axis close
to the centre of mass (the volume centroid of the mesh; the offset along the pad-width
direction costs most because gravity turns the object about the jaw axis), contact
normals aligned with the jaw axis (antipodal), approach clearance and distance to other
objects, and a contact patch that covers much of the pad height and sits in its middle.

Frames and units: world = table frame (z up, metres, table top at ``table_height``);
camera = OpenCV frame; object = bbox-centred model frame of
:class:`ycb_grasp.sim.objects.ObjectModel`. Yaw in radians, wrapped to [-pi/2, pi/2) because a
parallel jaw is symmetric under a half turn. ``tcp_z`` is the world z of the tool centre
point (midway between the pads, at the pads' vertical centre).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull

from ycb_grasp.sim.objects import ObjectModel
from ycb_grasp.sim.robot import wrap_half_turn
from ycb_grasp.sim.scene import MIN_TCP_HEIGHT as DEFAULT_MIN_TCP_Z  # the workspace's lowest TCP height, m


@dataclass(frozen=True)
class GripperGeometry:
    """Dimensions of the YCBGrasp parallel-jaw hand (``assets/gripper.xml``), metres.

    Along the jaw (closing) axis each finger is a pad of ``pad_thickness`` backed by a finger
    body; ``finger_thickness`` runs from the pad's inner face to the finger's outer face.
    ``pad_half_height`` is the pad's half extent in z about the TCP; the finger body and palm
    start ``finger_top`` above the TCP. Half widths are along the pad-width direction ``b``.
    """

    max_opening: float = 0.18
    pad_half_width: float = 0.011
    pad_half_height: float = 0.02
    pad_thickness: float = 0.006
    finger_half_width: float = 0.012
    finger_thickness: float = 0.018
    finger_top: float = 0.075
    palm_half_width: float = 0.025
    palm_half_length: float = 0.115
    min_tcp_z: float = DEFAULT_MIN_TCP_Z


@dataclass(frozen=True)
class ScoreWeights:
    """Weights of the score terms (each term lies in [0, 1])."""

    width: float = 1.0
    com: float = 3.0
    alignment: float = 1.5
    clearance: float = 1.0
    contact_height: float = 1.0
    pad_centring: float = 1.5


@dataclass(frozen=True)
class PlannerConfig:
    """Search grid and safety margins of :class:`GraspPlanner` (metres, radians).

    Attributes:
        yaw_steps: jaw yaws tried over 180 degrees.
        offset_step: spacing of the finger offsets along the pad-width direction.
        height_step: spacing of the fingertip heights tried.
        clearance: wanted gap between each open pad and the object when descending.
        min_clearance: smallest acceptable gap (tight spots such as a bowl's inside).
        collision_margin: extra room kept from other objects and from the target's other parts.
        palm_margin: room kept between the palm's underside and anything below it.
        finger_lead_tolerance: how far (beyond the pad thickness) the object may stick out above
            the pad before the finger body would touch it first.
        contact_band: points within this distance of an extreme form the contact patch.
        min_pad_edge: the middle of each contact patch must lie this far inside the pad's
            top and bottom edges (a contact on the very edge slips off).
        voxel: voxel size of the point downsampling.
        max_candidates: at most this many candidates are returned.
        weights: score weights.
    """

    yaw_steps: int = 24
    offset_step: float = 0.01
    height_step: float = 0.01
    clearance: float = 0.015
    min_clearance: float = 0.006
    collision_margin: float = 0.006
    palm_margin: float = 0.01
    finger_lead_tolerance: float = 0.002
    contact_band: float = 0.003
    min_pad_edge: float = 0.004
    voxel: float = 0.003
    max_candidates: int = 50
    weights: ScoreWeights = field(default_factory=ScoreWeights)

    def __post_init__(self) -> None:
        if self.yaw_steps < 1 or min(self.offset_step, self.height_step, self.voxel) <= 0:
            raise ValueError(f"yaw_steps must be >= 1 and offset_step, height_step, voxel > 0; got {self}")
        if not 0 < self.min_clearance <= self.clearance:
            raise ValueError(f"need 0 < min_clearance <= clearance; got {self.min_clearance}, {self.clearance}")


@dataclass(frozen=True)
class GraspCandidate:
    """One executable grasp in the world (= table) frame.

    Attributes:
        position: (3,) TCP position at the grasp, metres (z = ``tcp_z``).
        yaw: hand yaw about world z, radians in [-pi/2, pi/2) (yaw 0 closes along world y).
        jaw_axis: (3,) unit closing axis in the world frame, ``(-sin yaw, cos yaw, 0)``.
        width: distance between the two contact points (mesh cross-section at pad height), metres.
        opening: jaw opening to descend with, metres (``width`` plus clearance on both sides).
        tcp_height: TCP height above the table top, metres.
        score: weighted sum of ``terms`` (higher is better).
        terms: the individual score terms in [0, 1].
        com_offset: (3,) centre-of-mass offset from the TCP along (jaw axis, pad width, up), metres.
        clearance: smallest distance from the descending fingers to any other object, metres (inf if none).
    """

    position: np.ndarray
    yaw: float
    jaw_axis: np.ndarray
    width: float
    opening: float
    tcp_height: float
    score: float
    terms: dict[str, float]
    com_offset: np.ndarray
    clearance: float


class NoGraspError(ValueError):
    """No executable parallel-jaw grasp exists for the object in this pose (the message says why)."""


@dataclass(frozen=True)
class PointModel:
    """Downsampled surface points of an object with outward normals, model frame (metres)."""

    points: np.ndarray  # (N, 3)
    normals: np.ndarray  # (N, 3) unit
    com: np.ndarray  # (3,) volume centroid


def _face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) unit face normals and (F,) face areas of a triangle mesh."""
    tri = vertices[faces]  # (F, 3, 3)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # (F, 3), length = 2 area
    norm = np.linalg.norm(fn, axis=1)
    return fn / np.maximum(norm, 1e-15)[:, None], norm / 2


def volume_centroid(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3,) centroid of the solid a closed triangle mesh bounds (signed tetrahedra), same frame as the vertices.

    Raises:
        ValueError: if the enclosed volume is not positive (open or inside-out mesh).
    """
    tri = vertices[faces]
    vol6 = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))  # (F,) 6 x signed volume
    total = vol6.sum()
    if not np.isfinite(total) or total <= 0:
        raise ValueError(f"mesh encloses no positive volume ({total / 6:.3g} m^3); cannot compute its centre of mass")
    return (vol6[:, None] * tri.sum(axis=1)).sum(axis=0) / (4.0 * total)


def point_model(model: ObjectModel, voxel: float, samples_per_voxel: float = 2.0, seed: int = 0) -> PointModel:
    """Surface points of a model with outward normals, about one per ``voxel`` of surface (model frame, metres).

    The mesh vertices (which hold the exact extremes) and area-uniform surface samples (so
    that large flat faces with few vertices are covered too; seeded, deterministic) are
    voxel-downsampled to one averaged point and normal per occupied voxel.
    """
    v, f = model.vertices, model.faces
    fn, area = _face_normals(v, f)
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn * area[:, None])  # area-weighted vertex normals
    rng = np.random.default_rng(seed)
    n = int(min(200_000, np.ceil(samples_per_voxel * area.sum() / voxel**2)))
    face = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    tri = v[f[face]]  # (n, 3, 3)
    samples = (1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1] + (r1 * r2)[:, None] * tri[:, 2]
    pts_all = np.concatenate([v, samples])
    nrm_all = np.concatenate([vn, fn[face]])
    keys = np.floor((pts_all - pts_all.min(axis=0)) / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    pts = np.zeros((len(counts), 3))
    nrm = np.zeros((len(counts), 3))
    np.add.at(pts, inverse, pts_all)
    np.add.at(nrm, inverse, nrm_all)
    pts /= counts[:, None]
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    return PointModel(pts, nrm, volume_centroid(v, f))


def check_pose(R: np.ndarray, t: np.ndarray, what: str = "pose") -> tuple[np.ndarray, np.ndarray]:
    """Validate a rotation (3, 3) and translation (3,); returns them as float64 arrays.

    Raises:
        ValueError: on a wrong shape, NaN/inf values or a matrix that is not a rotation.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"{what}: need R of shape (3, 3) and t of shape (3,); got {R.shape} and {t.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError(f"{what} contains NaN or inf (R={R.tolist()}, t={t.tolist()}); "
                         "pass a finite pose, e.g. skip the object if the estimator found none")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
        raise ValueError(f"{what}: R is not a rotation matrix (R R^T != I or det < 0): {R.tolist()}")
    return R, t


class GraspPlanner:
    """Plans parallel-jaw grasps for YCB objects from a pose and the mesh (see the module docstring).

    Args:
        gripper: hand dimensions (default: the YCBGrasp hand).
        config: search grid, margins and score weights.
        table_height: world z of the table top, metres.
    """

    def __init__(self, gripper: GripperGeometry | None = None, config: PlannerConfig | None = None,
                 table_height: float = 0.0) -> None:
        self.gripper = gripper or GripperGeometry()
        self.config = config or PlannerConfig()
        self.table_height = float(table_height)
        self._cache: dict[int, tuple[ObjectModel, PointModel]] = {}  # id(model) -> (model kept alive, points)

    def points(self, model: ObjectModel) -> PointModel:
        """Downsampled points of ``model`` (cached per model)."""
        if id(model) not in self._cache:
            self._cache[id(model)] = (model, point_model(model, self.config.voxel))
        return self._cache[id(model)][1]

    def _world(self, model: ObjectModel, T_world_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pm = self.points(model)
        R, t = T_world_obj[:3, :3], T_world_obj[:3, 3]
        return pm.points @ R.T + t, pm.normals @ R.T, R @ pm.com + t

    def plan(self, T_world_obj: np.ndarray, model: ObjectModel,
             others: list[tuple[np.ndarray, ObjectModel]] | None = None,
             opening: float | None = None) -> list[GraspCandidate]:
        """Grasp candidates for the object, best first.

        Args:
            T_world_obj: (4, 4) model frame -> world of the target.
            model: the target's model.
            others: (T_world_obj (4, 4), model) of the other objects on the table, for clearance.
            opening: descend with exactly this jaw opening (metres), e.g. the grasp primitive's
                fully open hand; None picks the opening per candidate.

        Raises:
            NoGraspError: if no candidate passes the checks; the message gives the main reasons.
        """
        R, t = check_pose(T_world_obj[:3, :3], T_world_obj[:3, 3], "target pose")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        pts, nrm, com = self._world(model, T)
        other_pts = [np.zeros((0, 3))]
        other_names: list[str] = []
        for k, (T_o, m_o) in enumerate(others or []):
            R_o, t_o = check_pose(T_o[:3, :3], T_o[:3, 3], f"pose of other object {k} ({m_o.name})")
            T_oo = np.eye(4)
            T_oo[:3, :3], T_oo[:3, 3] = R_o, t_o
            other_pts.append(self._world(m_o, T_oo)[0])
            other_names.append(m_o.name)
        obs_pts = np.concatenate(other_pts)
        g = self.gripper
        if opening is not None and not 0 < opening <= g.max_opening:
            raise ValueError(f"opening must be in (0, {g.max_opening}] m; got {opening}")
        rejects: dict[str, int] = {}
        cands: list[GraspCandidate] = []
        for yaw in np.linspace(-np.pi / 2, np.pi / 2, self.config.yaw_steps, endpoint=False):
            cands.extend(self._plan_yaw(float(yaw), pts, nrm, com, obs_pts, opening, rejects))
        if not cands:
            width = self._narrowest_width(pts)
            reasons = ", ".join(f"{k}: {v}" for k, v in sorted(rejects.items(), key=lambda kv: -kv[1]))
            overlap = [n for n, p in zip(other_names, other_pts[1:]) if _overlaps_footprint(pts, p)]
            stacked = (f"; {', '.join(overlap)} overlap(s) the target's footprint (lying on it, under it or "
                       "leaning against it)") if overlap else ""
            raise NoGraspError(
                f"no parallel-jaw grasp for {model.name}: narrowest horizontal width {width:.3f} m "
                f"(stroke {g.max_opening} m, needs width + 2 x {self.config.min_clearance} m){stacked}; "
                f"rejected candidates by reason: {reasons or 'none generated'}")
        cands.sort(key=lambda c: -c.score)
        return cands[: self.config.max_candidates]

    def best(self, T_world_obj: np.ndarray, model: ObjectModel,
             others: list[tuple[np.ndarray, ObjectModel]] | None = None,
             opening: float | None = None) -> GraspCandidate:
        """The highest-scoring candidate of :meth:`plan`."""
        return self.plan(T_world_obj, model, others, opening)[0]

    def _narrowest_width(self, pts: np.ndarray) -> float:
        yaws = np.linspace(0, np.pi, 180, endpoint=False)
        axes = np.stack([-np.sin(yaws), np.cos(yaws)], axis=1)  # (Y, 2)
        s = pts[:, :2] @ axes.T  # (N, Y)
        return float((s.max(axis=0) - s.min(axis=0)).min())

    def _plan_yaw(self, yaw: float, pts: np.ndarray, nrm: np.ndarray, com: np.ndarray, obs: np.ndarray,
                  fixed_opening: float | None, rejects: dict[str, int]) -> list[GraspCandidate]:
        """Candidates at one jaw yaw over all finger offsets and heights."""
        cfg, g = self.config, self.gripper
        a = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # jaw (closing) axis
        b = np.array([np.cos(yaw), np.sin(yaw), 0.0])  # pad-width direction
        s, w, z = pts @ a, pts @ b, pts[:, 2]  # (N,) coordinates along a, b, up
        ns = nrm @ a  # (N,) normal component along the jaw axis
        os_, ow, oz = obs @ a, obs @ b, obs[:, 2]
        frame = _JawFrame(yaw, a, float(com @ a), float(com @ b), float(com[2]))
        top = float(z.max())
        tip_min = self.table_height + g.min_tcp_z - g.pad_half_height
        # fingertip heights: from the lowest reachable up to just below the top, as deep as the palm allows
        tip_lo = max(tip_min, top + cfg.palm_margin - g.finger_top - g.pad_half_height)
        tips = np.arange(tip_lo, top - 0.005, cfg.height_step)
        n_off = int(np.floor((w.max() - w.min()) / 2 / cfg.offset_step))
        offsets = frame.com_b + cfg.offset_step * np.arange(-n_off - 1, n_off + 2)
        offsets = offsets[(offsets >= w.min()) & (offsets <= w.max())]
        out = []
        for beta in offsets:
            palm = np.nonzero(np.abs(w - beta) <= g.palm_half_width + cfg.palm_margin)[0]  # widest band
            wp = w[palm]
            band = np.abs(wp - beta) <= g.finger_half_width + cfg.collision_margin
            if not band.any():
                continue
            pad = np.abs(wp - beta) <= g.pad_half_width
            opalm = np.nonzero(np.abs(ow - beta) <= g.palm_half_width + cfg.palm_margin)[0]
            oband = np.abs(ow[opalm] - beta) <= g.finger_half_width + cfg.collision_margin
            sp, zp, nsp = s[palm], z[palm], ns[palm]
            for tip in tips:
                cut = _Slice(float(beta), float(tip), sp, zp, nsp, band, pad, os_[opalm], oz[opalm], oband)
                out.extend(self._candidate(frame, cut, fixed_opening, rejects))
        return out

    def _candidate(self, frame: _JawFrame, cut: _Slice, fixed_opening: float | None,
                   rejects: dict[str, int]) -> list[GraspCandidate]:
        """All runs of occupied intervals at one (yaw, offset, fingertip height) that pass the checks."""
        cfg, g = self.config, self.gripper
        tip, s, z, band, pad, os_, oz, oband = cut.tip, cut.s, cut.z, cut.band, cut.pad, cut.os_, cut.oz, cut.oband
        tcp_z = tip + g.pad_half_height
        finger_need = g.finger_thickness + cfg.min_clearance + cfg.collision_margin
        col = band & (z >= tip - cfg.collision_margin)  # target points a descending finger would hit
        if not col.any():
            _count(rejects, "nothing at this height")
            return []
        cs = np.sort(s[col])
        breaks = np.nonzero(np.diff(cs) > finger_need)[0]
        starts = cs[np.concatenate(([0], breaks + 1))]  # (K,) interval start along the jaw axis
        ends = cs[np.concatenate((breaks, [cs.size - 1]))]  # (K,)
        o_s = os_[oband & (oz >= tip - cfg.collision_margin)]
        pad_zone = pad & (z >= tip) & (z <= tip + 2 * g.pad_half_height)
        finger_zone = band & (z >= tip) & (z <= tcp_z + g.finger_top)
        palm_top = tcp_z + g.finger_top - cfg.palm_margin
        high, o_high = z > palm_top, oz > palm_top  # points the palm could hit
        out = []
        k = len(starts)
        for i in range(k):
            for j in range(i, k):
                lo, hi = starts[i], ends[j]
                if np.any((o_s >= lo) & (o_s <= hi)):
                    _count(rejects, "other object between the fingers")
                    continue
                in_run = (s >= lo) & (s <= hi)
                pz = pad_zone & in_run
                if not pz.any():
                    _count(rejects, "no surface at pad height")
                    continue
                c_lo, c_hi = float(s[pz].min()), float(s[pz].max())
                fz = finger_zone & in_run
                lead = g.pad_thickness - cfg.finger_lead_tolerance
                if s[fz].min() < c_lo - lead or s[fz].max() > c_hi + lead:
                    _count(rejects, "finger body would touch before the pad")
                    continue
                near_lo = pz & (s <= c_lo + cfg.contact_band)  # contact patches
                near_hi = pz & (s >= c_hi - cfg.contact_band)
                mid = np.array([np.ptp(z[near_lo]), np.ptp(z[near_hi])]) / 2 + [z[near_lo].min(), z[near_hi].min()]
                edge = float(np.minimum(mid - tip, tip + 2 * g.pad_half_height - mid).min())
                if edge < cfg.min_pad_edge:
                    _count(rejects, "contact on the pad's edge")
                    continue
                centre = 0.5 * (c_lo + c_hi)
                left_nb = ends[i - 1] if i > 0 else -np.inf
                right_nb = starts[j + 1] if j + 1 < k else np.inf
                if o_s.size:
                    left_o, right_o = o_s[o_s < lo], o_s[o_s > hi]
                    left_nb = max(left_nb, left_o.max()) if left_o.size else left_nb
                    right_nb = min(right_nb, right_o.min()) if right_o.size else right_nb
                need_half = max(centre - lo, hi - centre)
                half_lo = need_half + cfg.min_clearance
                half_hi = min(centre - left_nb, right_nb - centre) - g.finger_thickness - cfg.collision_margin
                half_hi = min(half_hi, g.max_opening / 2)
                if fixed_opening is not None:
                    half = fixed_opening / 2
                    if not half_lo <= half <= half_hi:
                        _count(rejects, "fixed opening does not fit")
                        continue
                else:
                    if half_lo > half_hi:
                        _count(rejects, "too wide for the stroke" if half_lo > g.max_opening / 2
                               else "no room for a finger")
                        continue
                    half = min(half_hi, need_half + cfg.clearance)
                # palm: nothing under it within the finger length above the TCP
                span = g.palm_half_length + cfg.palm_margin
                if np.any(high & (np.abs(s - centre) <= span)) or np.any(o_high & (np.abs(os_ - centre) <= span)):
                    _count(rejects, "palm would hit the object")
                    continue
                grip = _Grip(tcp_z, centre, c_lo, c_hi, half, need_half, near_lo, near_hi, edge, left_nb, right_nb,
                             o_s.size > 0)
                out.append(self._score(frame, cut, grip))
        return out

    def _score(self, frame: _JawFrame, cut: _Slice, grip: _Grip) -> GraspCandidate:
        cfg, g, wts = self.config, self.gripper, self.config.weights
        yaw, a, beta, z, ns = frame.yaw, frame.a, cut.beta, cut.z, cut.ns
        tcp_z, centre, half, need_half = grip.tcp_z, grip.centre, grip.half, grip.need_half
        near_lo, near_hi, left_nb, right_nb = grip.near_lo, grip.near_hi, grip.left_nb, grip.right_nb
        com_s, com_b, com_z = frame.com_s, frame.com_b, frame.com_z
        width = grip.c_hi - grip.c_lo
        # antipodal: outward normals at the contacts point against the closing directions (-a at lo, +a at hi)
        align = float(min(np.clip(-ns[near_lo].mean(), 0, 1), np.clip(ns[near_hi].mean(), 0, 1)))
        patch = min(np.ptp(z[near_lo]), np.ptp(z[near_hi])) / (2 * g.pad_half_height)
        d_b, d_s, d_z = com_b - beta, com_s - centre, com_z - tcp_z
        gap = min(centre - left_nb, right_nb - centre) - half - g.finger_thickness  # to the nearest obstacle
        clearance = float(gap) if grip.has_others else float("inf")
        terms = {
            "width": 1.0 - width / g.max_opening,
            "com": float(np.exp(-((d_b / 0.02) ** 2) - (d_s / 0.06) ** 2 - (d_z / 0.15) ** 2)),
            "alignment": align,
            "clearance": float(min(1.0, (half - need_half) / cfg.clearance) * min(1.0, gap / 0.03)),
            "contact_height": float(np.clip(patch, 0, 1)),
            "pad_centring": float(np.clip(grip.edge / g.pad_half_height, 0, 1)),
        }
        score = sum(getattr(wts, k) * v for k, v in terms.items())
        xy = np.array([centre * a[0] + beta * np.cos(yaw), centre * a[1] + beta * np.sin(yaw)])
        return GraspCandidate(
            position=np.array([xy[0], xy[1], tcp_z]), yaw=float(wrap_half_turn(yaw)), jaw_axis=a.copy(),
            width=float(width), opening=float(2 * half), tcp_height=float(tcp_z - self.table_height),
            score=float(score), terms=terms, com_offset=np.array([d_s, d_b, d_z]), clearance=clearance)


@dataclass(frozen=True)
class _JawFrame:
    """One jaw yaw: closing axis ``a`` (3,), and the target's centre of mass along a, b and up (m)."""

    yaw: float
    a: np.ndarray
    com_s: float
    com_b: float
    com_z: float


@dataclass(frozen=True)
class _Slice:
    """The points under the palm at one finger offset ``beta`` and fingertip height ``tip`` (m).

    ``s, z, ns``: target points' coordinate along the jaw axis, height, normal along the axis;
    ``band`` / ``pad``: masks of those in the fingers' / pads' band; ``os_, oz, oband``: the
    same for the other objects' points.
    """

    beta: float
    tip: float
    s: np.ndarray
    z: np.ndarray
    ns: np.ndarray
    band: np.ndarray
    pad: np.ndarray
    os_: np.ndarray
    oz: np.ndarray
    oband: np.ndarray


@dataclass(frozen=True)
class _Grip:
    """One accepted closing: TCP height, jaw centre and contacts along the axis, the half opening and
    the half width it needs, the contact patches (masks into the slice), pad-edge distance, and the
    nearest neighbours along the axis (m)."""

    tcp_z: float
    centre: float
    c_lo: float
    c_hi: float
    half: float
    need_half: float
    near_lo: np.ndarray
    near_hi: np.ndarray
    edge: float
    left_nb: float
    right_nb: float
    has_others: bool


def _overlaps_footprint(target: np.ndarray, other: np.ndarray, inset: float = 0.005) -> bool:
    """True if points of ``other`` (P, 3) lie over or under the target's top-view convex hull shrunk by ``inset``."""
    hull = ConvexHull(target[:, :2])
    eq = hull.equations  # (H, 3): a x + b y + c <= 0 inside, (a, b) unit
    return bool(np.any(np.all(other[:, :2] @ eq[:, :2].T + eq[:, 2] <= -inset, axis=1)))


def _count(rejects: dict[str, int], reason: str) -> None:
    rejects[reason] = rejects.get(reason, 0) + 1
