"""Ground-truth labels of the intruders in one camera frame (pure numpy).

Definitions (camera frame x right, y down, z forward; pixels as in :mod:`renderer.rig`):

- ``center_px``: pinhole projection of the intruder's centre (NaN if it is not in front).
- ``box_px``: (u_min, v_min, u_max, v_max) of the projected mesh vertices (the silhouette's
  bounding box), clipped to the image; ``box_unclipped_px`` before clipping.
- ``size_px``: the paper's apparent size f l / d (l = frontal diagonal, d = range).
- ``range_m``: distance from the camera centre to the intruder's centre.
- ``in_front``: the centre is in front of the near plane; ``beyond_far``: range > far plane.
- ``in_frame``: in front, within the far plane, and the box overlaps the image.
- ``occluded``: the line of sight to the centre is blocked by the ground (the intruder is
  below it), by a tree line (the scene's walls, if given), or passes within another,
  nearer intruder's bounding sphere (radius l / 2).
- ``visible``: in_frame and not occluded.
- ``above_horizon``: the line of sight rises above the local horizontal (flat earth), i.e.
  the background behind the intruder is sky; ``elevation_rad`` is that angle.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from renderer.rig import CameraPose, RigCamera, euler_to_R_ned_body, project_ned_points
from renderer.textures import TreeWalls


@dataclass(frozen=True)
class IntruderGeometry:
    """What the labels need to know about one intruder at one instant.

    Attributes:
        platform: platform id or airframe name.
        p_ned_m: (3,) centre in NED, m.
        euler_rad: (3,) roll, pitch, yaw (NED -> body FRD), rad.
        frontal_diagonal_m: l, m.
        vertices_body_m: (n, 3) mesh vertices in body FRD, m.
    """

    platform: str
    p_ned_m: np.ndarray
    euler_rad: np.ndarray
    frontal_diagonal_m: float
    vertices_body_m: np.ndarray


@dataclass(frozen=True)
class IntruderLabel:
    """Ground truth of one intruder in one camera frame (definitions: module docstring).

    Attributes:
        intruder_index: index of the intruder in the render call's list.
        platform: platform id.
        center_px: (2,) u, v of the projected centre, px (NaN if not in front).
        box_px: (4,) u_min, v_min, u_max, v_max clipped to the image, px (NaN if none).
        box_unclipped_px: (4,) the same before clipping, px (NaN if not in front).
        size_px: f l / d, px.
        range_m: camera-to-centre distance, m.
        depth_m: the centre's z in the camera frame, m.
        elevation_rad: line-of-sight elevation above the local horizontal, rad.
        in_front: centre in front of the near plane.
        beyond_far: range beyond the far plane.
        in_frame: in front, within far, box overlapping the image.
        center_in_frame: the projected centre lies inside the image.
        occluded: line of sight blocked (ground or a nearer intruder).
        visible: in_frame and not occluded.
        above_horizon: elevation_rad > 0 (sky background).
    """

    intruder_index: int
    platform: str
    center_px: np.ndarray
    box_px: np.ndarray
    box_unclipped_px: np.ndarray
    size_px: float
    range_m: float
    depth_m: float
    elevation_rad: float
    in_front: bool
    beyond_far: bool
    in_frame: bool
    center_in_frame: bool
    occluded: bool
    visible: bool
    above_horizon: bool

    @property
    def box_wh_px(self) -> np.ndarray:
        """(2,) width and height of the clipped box, px (NaN if none)."""
        return np.array([self.box_px[2] - self.box_px[0], self.box_px[3] - self.box_px[1]])


def _segment_hits_sphere(
    origin: np.ndarray, target: np.ndarray, center: np.ndarray, radius: float
) -> bool:
    """Tell whether the segment origin -> target passes within ``radius`` of ``center``."""
    seg = target - origin
    length2 = float(seg @ seg)
    if length2 <= 0.0:
        return False
    t = float(np.clip((center - origin) @ seg / length2, 0.0, 1.0))
    closest = origin + t * seg
    return float(np.linalg.norm(center - closest)) < radius and t < 1.0


def _blocked_by_walls(
    origin: np.ndarray, target: np.ndarray, walls: TreeWalls, ground_down_m: float
) -> bool:
    """Tell whether the segment origin -> target (NED, m) passes through a tree line."""
    if walls.n == 0:
        return False
    c, q = origin[:2], target[:2]
    r = q - c
    a = walls.p0_ne_m
    sv = walls.p1_ne_m - a
    denom = r[0] * sv[:, 1] - r[1] * sv[:, 0]
    ac = a - c
    ok = np.abs(denom) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ac[:, 0] * sv[:, 1] - ac[:, 1] * sv[:, 0]) / denom
        u = (ac[:, 0] * r[1] - ac[:, 1] * r[0]) / denom
    hit = ok & (t >= 0.0) & (t <= 1.0) & (u >= 0.0) & (u <= 1.0)
    if not np.any(hit):
        return False
    alt = ground_down_m - (origin[2] + t[hit] * (target[2] - origin[2]))
    return bool(np.any(alt < walls.height_m[hit]))


def compute_labels(
    camera: RigCamera,
    pose: CameraPose,
    intruders: Sequence[IntruderGeometry],
    near_m: float,
    far_m: float,
    ground_down_m: float = 0.0,
    walls: TreeWalls | None = None,
) -> tuple[IntruderLabel, ...]:
    """Labels of ``intruders`` seen by ``camera`` at ``pose``.

    Args:
        camera: the rig camera (intrinsics).
        pose: its pose in NED.
        intruders: the intruders of the frame.
        near_m: near clipping distance, m (targets nearer than this along z: not in front).
        far_m: far plane, m (targets with range beyond it: not visible).
        ground_down_m: the ground's D coordinate in NED, m (0 = the site origin's level).
        walls: the scene's tree lines (occluders), if any.
    """
    k = camera.intrinsics
    w, h = k.width_px, k.height_px
    labels = []
    ranges = [float(np.linalg.norm(g.p_ned_m - pose.p_ned_m)) for g in intruders]
    for i, geo in enumerate(intruders):
        p = np.asarray(geo.p_ned_m, dtype=float)
        los = p - pose.p_ned_m
        rng_m = ranges[i]
        uv_c, z_c = project_ned_points(camera, pose, p)
        depth = float(z_c[0])
        in_front = depth > near_m
        beyond_far = rng_m > far_m
        center = uv_c[0] if in_front else np.full(2, np.nan)
        R = euler_to_R_ned_body(geo.euler_rad)  # noqa: N806
        verts_ned = p + geo.vertices_body_m @ R.T
        uv_v, z_v = project_ned_points(camera, pose, verts_ned)
        ok = z_v > near_m
        if in_front and np.any(ok):
            u0, v0 = np.min(uv_v[ok], axis=0)
            u1, v1 = np.max(uv_v[ok], axis=0)
            unclipped = np.array([u0, v0, u1, v1])
            lo_u, lo_v, hi_u, hi_v = -0.5, -0.5, w - 0.5, h - 0.5  # image edges, px
            overlaps = u1 >= lo_u and u0 <= hi_u and v1 >= lo_v and v0 <= hi_v
            box = (
                np.array([max(u0, lo_u), max(v0, lo_v), min(u1, hi_u), min(v1, hi_v)])
                if overlaps
                else np.full(4, np.nan)
            )
        else:
            unclipped = np.full(4, np.nan)
            box = np.full(4, np.nan)
            overlaps = False
        in_frame = bool(in_front and not beyond_far and overlaps)
        center_in_frame = bool(
            in_front and -0.5 <= center[0] <= w - 0.5 and -0.5 <= center[1] <= h - 0.5
        )
        occluded = bool(p[2] > ground_down_m)  # below the ground
        if not occluded and walls is not None and in_front:
            occluded = _blocked_by_walls(pose.p_ned_m, p, walls, ground_down_m)
        for j, other in enumerate(intruders):
            if (
                j != i
                and ranges[j] < rng_m
                and _segment_hits_sphere(
                    pose.p_ned_m,
                    p,
                    np.asarray(other.p_ned_m, float),
                    0.5 * other.frontal_diagonal_m,
                )
            ):
                occluded = True
        horiz = float(np.hypot(los[0], los[1]))
        elevation = float(np.arctan2(-los[2], horiz))
        labels.append(
            IntruderLabel(
                intruder_index=i,
                platform=geo.platform,
                center_px=center,
                box_px=box,
                box_unclipped_px=unclipped,
                size_px=float(k.fy_px * geo.frontal_diagonal_m / max(rng_m, 1e-9)),
                range_m=rng_m,
                depth_m=depth,
                elevation_rad=elevation,
                in_front=bool(in_front),
                beyond_far=bool(beyond_far),
                in_frame=in_frame,
                center_in_frame=center_in_frame,
                occluded=occluded,
                visible=bool(in_frame and not occluded),
                above_horizon=elevation > 0.0,
            )
        )
    return tuple(labels)
