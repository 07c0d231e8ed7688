"""The ownship's camera rig (DESIGN.md section 7) and the pinhole model the labels use.

Six Sony IMX264 cameras read at 1224 x 1024 grayscale, f = 1142.4 px (48.3 deg vertical,
56.4 deg horizontal each), yaw offsets spread evenly so that together they cover 220 deg
horizontally, mounted under the ownship. Pure numpy: no VTK here.

Frames: site NED, body FRD, camera x right / y down / z forward (OpenCV). Pixel coordinates
follow OpenCV: the centre of the top-left pixel is (0, 0), u to the right, v down; the
principal point of a centred camera is ((W - 1) / 2, (H - 1) / 2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from renderer.errors import RendererError

IMX264_WIDTH_PX = 1224
IMX264_HEIGHT_PX = 1024
IMX264_FOCAL_PX = 1142.4
RIG_HORIZONTAL_FOV_DEG = 220.0
N_RIG_CAMERAS = 6
DEFAULT_ACTIVE_CAMERAS = (2, 3)  # the two forward-most cameras (the paper ran two)
DEFAULT_CAMERA_RATE_HZ = 8.0
TICK_HZ = 600  # the simulation's tick (DESIGN.md section 3); camera rates must divide it

# Camera axes (x right, y down, z forward) expressed in body FRD for a camera looking forward.
_R_BODY_CAM_FORWARD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def rot_x(angle_rad: float) -> np.ndarray:
    """(3, 3) active rotation about x by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """(3, 3) active rotation about y by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """(3, 3) active rotation about z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_to_R_ned_body(euler_rad: np.ndarray) -> np.ndarray:
    """(3, 3) R_ned_body from ZYX Euler angles (roll, pitch, yaw), rad: v_ned = R @ v_body."""
    roll, pitch, yaw = (float(a) for a in np.asarray(euler_rad, dtype=float).reshape(3))
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (no distortion).

    Attributes:
        width_px, height_px: image size, px.
        fx_px, fy_px: focal lengths, px (the renderer needs fx == fy: square pixels).
        cx_px, cy_px: principal point, px (OpenCV convention, see module docstring).
    """

    width_px: int = IMX264_WIDTH_PX
    height_px: int = IMX264_HEIGHT_PX
    fx_px: float = IMX264_FOCAL_PX
    fy_px: float = IMX264_FOCAL_PX
    cx_px: float = (IMX264_WIDTH_PX - 1) / 2.0
    cy_px: float = (IMX264_HEIGHT_PX - 1) / 2.0

    def __post_init__(self) -> None:
        if self.width_px < 8 or self.height_px < 8:
            raise RendererError(
                f"camera size {self.width_px} x {self.height_px}: width_px and height_px "
                "must be at least 8"
            )
        if self.fx_px <= 0.0 or self.fy_px <= 0.0:
            raise RendererError("fx_px and fy_px must be positive")

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the standard name of the matrix
        """(3, 3) camera matrix, px."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    @property
    def vertical_fov_rad(self) -> float:
        """Full vertical field of view, rad."""
        return 2.0 * float(np.arctan(self.height_px / (2.0 * self.fy_px)))

    @property
    def horizontal_fov_rad(self) -> float:
        """Full horizontal field of view, rad."""
        return 2.0 * float(np.arctan(self.width_px / (2.0 * self.fx_px)))

    def scaled(self, factor: float) -> CameraIntrinsics:
        """Return the same field of view at ``factor`` times the resolution (f, size scale)."""
        w = int(round(self.width_px * factor))
        h = int(round(self.height_px * factor))
        return CameraIntrinsics(
            width_px=w,
            height_px=h,
            fx_px=self.fx_px * w / self.width_px,
            fy_px=self.fy_px * h / self.height_px,
            cx_px=(self.cx_px + 0.5) * w / self.width_px - 0.5,
            cy_px=(self.cy_px + 0.5) * h / self.height_px - 0.5,
        )


@dataclass(frozen=True)
class RigCamera:
    """One camera of the rig, with the fields of ``visafe.types.CameraModel``.

    The lead converts with ``CameraModel(**dataclasses.asdict(rig_camera))``.

    Attributes:
        camera_id: index in the rig (0 = leftmost).
        width_px, height_px: image size, px.
        fx_px, fy_px, cx_px, cy_px: intrinsics, px.
        R_body_cam: (3, 3) rotation taking camera-frame vectors to body FRD.
        t_body_cam_m: (3,) camera centre in the body frame, m.
    """

    camera_id: int
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    R_body_cam: np.ndarray  # noqa: N815 - frame-named per DESIGN.md
    t_body_cam_m: np.ndarray

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The camera's intrinsics."""
        return CameraIntrinsics(
            self.width_px, self.height_px, self.fx_px, self.fy_px, self.cx_px, self.cy_px
        )


def R_body_cam_from_mount(yaw_rad: float, pitch_rad: float) -> np.ndarray:  # noqa: N802
    """(3, 3) R_body_cam of a camera yawed right by ``yaw_rad`` and pitched up by ``pitch_rad``."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ _R_BODY_CAM_FORWARD


def even_yaw_offsets_rad(n: int, total_hfov_rad: float, camera_hfov_rad: float) -> np.ndarray:
    """(n,) yaw offsets, rad, left to right, spread evenly so the union spans ``total_hfov_rad``."""
    half_span = 0.5 * (total_hfov_rad - camera_hfov_rad)
    if n == 1:
        return np.zeros(1)
    return np.linspace(-half_span, half_span, n)


@dataclass(frozen=True)
class CameraRig:
    """The ownship's cameras: intrinsics, mounts, which render and how often.

    Attributes:
        intrinsics: shared pinhole intrinsics of every camera.
        yaw_offsets_rad: (n_cameras,) yaw of each camera right of the nose, rad.
        pitch_rad: common pitch of the cameras (positive up), rad.
        t_body_cam_m: (3,) mount point of the rig in body FRD, m (under the ownship: +z).
        active_cameras: ids of the cameras that render.
        rate_hz: frame rate of the active cameras, Hz.
    """

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    yaw_offsets_rad: np.ndarray = field(
        default_factory=lambda: even_yaw_offsets_rad(
            N_RIG_CAMERAS,
            np.radians(RIG_HORIZONTAL_FOV_DEG),
            CameraIntrinsics().horizontal_fov_rad,
        )
    )
    pitch_rad: float = 0.0
    t_body_cam_m: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.15]))
    active_cameras: tuple[int, ...] = DEFAULT_ACTIVE_CAMERAS
    rate_hz: float = DEFAULT_CAMERA_RATE_HZ

    def __post_init__(self) -> None:
        n = len(self.yaw_offsets_rad)
        for cam in self.active_cameras:
            if not 0 <= cam < n:
                raise RendererError(
                    f"active_cameras: camera id {cam} out of range; allowed: 0..{n - 1}"
                )
        ticks = TICK_HZ / self.rate_hz if self.rate_hz > 0.0 else 0.0
        if self.rate_hz <= 0.0 or abs(ticks - round(ticks)) > 1e-9:
            raise RendererError(
                f"rate_hz = {self.rate_hz}: the camera rate must divide the {TICK_HZ} Hz tick "
                "(e.g. 1, 2, 4, 5, 6, 8, 10, 12, 15, 20, 24, 25, 30 Hz)"
            )

    @property
    def n_cameras(self) -> int:
        """Number of cameras on the rig."""
        return len(self.yaw_offsets_rad)

    def check_camera(self, camera_id: int) -> None:
        """Raise :class:`RendererError` if ``camera_id`` is not on the rig."""
        if not 0 <= int(camera_id) < self.n_cameras:
            raise RendererError(
                f"camera id {camera_id} not on the rig; allowed: 0..{self.n_cameras - 1}"
            )

    def camera(self, camera_id: int) -> RigCamera:
        """Return the :class:`RigCamera` (CameraModel fields) of ``camera_id``."""
        self.check_camera(camera_id)
        k = self.intrinsics
        return RigCamera(
            camera_id=int(camera_id),
            width_px=k.width_px,
            height_px=k.height_px,
            fx_px=k.fx_px,
            fy_px=k.fy_px,
            cx_px=k.cx_px,
            cy_px=k.cy_px,
            R_body_cam=R_body_cam_from_mount(
                float(self.yaw_offsets_rad[camera_id]), self.pitch_rad
            ),
            t_body_cam_m=np.array(self.t_body_cam_m, dtype=float),
        )

    def cameras(self, camera_ids: Sequence[int] | None = None) -> list[RigCamera]:
        """Return the cameras ``camera_ids`` (default: every camera of the rig)."""
        ids = range(self.n_cameras) if camera_ids is None else camera_ids
        return [self.camera(c) for c in ids]


@dataclass(frozen=True)
class CameraPose:
    """Pose of one camera in the site frame at one instant.

    Attributes:
        R_ned_cam: (3, 3) rotation taking camera-frame vectors to NED.
        p_ned_m: (3,) camera centre in NED, m.
    """

    R_ned_cam: np.ndarray  # noqa: N815
    p_ned_m: np.ndarray


def camera_pose(camera: RigCamera, p_own_ned: np.ndarray, euler_own_rad: np.ndarray) -> CameraPose:
    """Pose of ``camera`` for an ownship at ``p_own_ned`` (m) with attitude ``euler_own_rad``."""
    R_ned_body = euler_to_R_ned_body(euler_own_rad)  # noqa: N806
    return CameraPose(
        R_ned_cam=R_ned_body @ camera.R_body_cam,
        p_ned_m=np.asarray(p_own_ned, dtype=float) + R_ned_body @ camera.t_body_cam_m,
    )


def ned_to_camera(pose: CameraPose, p_ned: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame coordinates, m, of the NED points ``p_ned`` (N, 3) or (3,)."""
    p = np.atleast_2d(np.asarray(p_ned, dtype=float))
    return (p - pose.p_ned_m) @ pose.R_ned_cam


def project_camera_points(
    intrinsics: CameraIntrinsics, p_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of camera-frame points.

    Args:
        intrinsics: the camera.
        p_cam: (N, 3) points in the camera frame, m.

    Returns:
        uv: (N, 2) pixel coordinates, px (NaN where the point is not in front, z <= 0).
        z: (N,) depth along the optical axis, m.
    """
    p = np.atleast_2d(np.asarray(p_cam, dtype=float))
    z = p[:, 2]
    uv = np.full((p.shape[0], 2), np.nan)
    front = z > 0.0
    uv[front, 0] = intrinsics.fx_px * p[front, 0] / z[front] + intrinsics.cx_px
    uv[front, 1] = intrinsics.fy_px * p[front, 1] / z[front] + intrinsics.cy_px
    return uv, z


def project_ned_points(
    camera: RigCamera, pose: CameraPose, p_ned: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(uv (N, 2) px, depth z (N,) m) of NED points seen by ``camera`` at ``pose``."""
    return project_camera_points(camera.intrinsics, ned_to_camera(pose, p_ned))
