"""The rendering service the simulation loop calls once per camera frame.

One offscreen render window per service, kept alive across frames and re-posed for every
camera; each frame is rendered explicitly and the render window's pixels are read back as
numpy (pyvista's ``screenshot()`` leaks, pyvista issue 2252, and does not re-render).

Headless: VTK's EGL window (``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow``, set by this
package before VTK creates a window unless the caller set it) with Mesa's llvmpipe or a
GPU driver; no X server. Worker processes: construct the service inside the worker (e.g.
in a pool initializer); do not fork a process that already holds a render window (use the
"spawn" or "forkserver" start method in that case).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import vtk  # noqa: E402
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402

from aircraft import AircraftState, AirframeDimensions  # noqa: E402
from renderer.errors import RendererError  # noqa: E402
from renderer.labels import IntruderGeometry, IntruderLabel, compute_labels  # noqa: E402
from renderer.meshes import IntruderMesh, build_intruder_mesh  # noqa: E402
from renderer.rig import CameraPose, CameraRig, RigCamera, camera_pose  # noqa: E402
from renderer.rig import euler_to_R_ned_body as _R_ned_body  # noqa: E402
from renderer.scene import FogCamera, Scene, SceneConfig  # noqa: E402

IntruderSpec = tuple[str | AirframeDimensions, AircraftState]
_NOISE_POOL = 8


@dataclass(frozen=True)
class CameraFrame:
    """One rendered camera image with its ground truth.

    Attributes:
        camera_id: rig camera index.
        time_s: capture time, s.
        image: (H, W) uint8 grayscale image (row 0 at the top).
        labels: one label per intruder of the render call, in order.
        pose: the camera's pose in NED at capture.
    """

    camera_id: int
    time_s: float
    image: np.ndarray
    labels: tuple[IntruderLabel, ...]
    pose: CameraPose


def _dims_key(platform_or_dims: str | AirframeDimensions) -> str:
    if isinstance(platform_or_dims, AirframeDimensions):
        return "dims:" + repr(platform_or_dims)
    return str(platform_or_dims)


class RenderService:
    """Offscreen renderer of the rig's cameras for one scene (site + weather + seed).

    Args:
        scene: the scene configuration.
        rig: the camera rig (every camera shares its intrinsics; fx must equal fy and the
            principal point must be the image centre).
    """

    def __init__(self, scene: SceneConfig | None = None, rig: CameraRig | None = None) -> None:
        self.config = scene if scene is not None else SceneConfig()
        self.rig = rig if rig is not None else CameraRig()
        k = self.rig.intrinsics
        if abs(k.fx_px - k.fy_px) > 1e-9 * k.fx_px:
            raise RendererError(f"renderer needs fx_px == fy_px, got {k.fx_px}, {k.fy_px}")
        if (
            abs(k.cx_px - (k.width_px - 1) / 2.0) > 1e-6
            or abs(k.cy_px - (k.height_px - 1) / 2.0) > 1e-6
        ):
            raise RendererError(
                "renderer needs the principal point at the image centre "
                f"(cx_px = {(k.width_px - 1) / 2.0}, cy_px = {(k.height_px - 1) / 2.0})"
            )
        self._window = vtk.vtkRenderWindow()
        self._window.SetOffScreenRendering(1)
        self._window.SetMultiSamples(int(self.config.multisamples))
        self._window.SetAlphaBitPlanes(0)
        self._window.SetSize(k.width_px, k.height_px)
        self._renderer = vtk.vtkRenderer()
        self._renderer.SetUseFXAA(False)
        self._window.AddRenderer(self._renderer)
        self._camera = self._renderer.GetActiveCamera()
        self._camera.SetViewAngle(float(np.degrees(k.vertical_fov_rad)))
        self._camera.SetClippingRange(self.config.near_m, self.config.clip_far_m)
        self.scene = Scene(
            self._renderer,
            self.config,
            FogCamera(self.config.near_m, self.config.clip_far_m, k.fy_px, k.width_px, k.height_px),
        )
        self._pixels = vtk.vtkUnsignedCharArray()
        self._meshes: dict[str, IntruderMesh] = {}
        self._frames = 0
        self._closed = False
        w = self.scene.weather
        rng = np.random.default_rng(np.random.SeedSequence(self.config.seed, spawn_key=(7,)))
        shape = (k.height_px, k.width_px)
        # Sensor noise: a pool of frames, each split into its positive and negative parts so
        # that saturating uint8 add/subtract (cv2) applies it without a wider copy.
        self._noise: list[tuple[np.ndarray, np.ndarray]] = []
        if w.noise_sigma_dn > 0.0:
            for _ in range(_NOISE_POOL):
                n = np.clip(np.rint(rng.standard_normal(shape) * w.noise_sigma_dn), -255, 255)
                self._noise.append(
                    (np.clip(n, 0, None).astype(np.uint8), np.clip(-n, 0, None).astype(np.uint8))
                )
        lut = (np.arange(256, dtype=np.float64) - 128.0) * w.contrast + 128.0
        self._lut = np.clip(np.rint(lut), 0, 255).astype(np.uint8)
        self._rain = self._rain_layer(rng, shape, w.rain_streaks) if w.rain_streaks > 0 else None
        self.window_class = self._window.GetClassName()

    # ------------------------------------------------------------------ public API

    @property
    def frames_rendered(self) -> int:
        """Number of camera frames rendered so far."""
        return self._frames

    def mesh(self, platform_or_dims: str | AirframeDimensions) -> IntruderMesh:
        """Return the (cached) mesh of a platform id or of explicit dimensions."""
        key = _dims_key(platform_or_dims)
        if key not in self._meshes:
            self._meshes[key] = build_intruder_mesh(platform_or_dims)
        return self._meshes[key]

    def set_markers(
        self, points_ned: np.ndarray, radius_m: float = 0.2, luminance: float = 1.0
    ) -> None:
        """Draw unlit spheres at ``points_ned`` (N, 3), m, in later frames (empty: none)."""
        pts = np.asarray(points_ned, dtype=float).reshape(-1, 3)
        self.scene.set_markers(pts, radius_m, luminance)

    def render(
        self,
        time_s: float,
        ownship: AircraftState,
        intruders: Sequence[IntruderSpec] = (),
        cameras: Sequence[int] | None = None,
        post_process: bool = True,
    ) -> list[CameraFrame]:
        """Render the cameras ``cameras`` (default: the rig's active ones) at ``time_s``.

        Args:
            time_s: capture time, s (also selects the sensor-noise pattern).
            ownship: the ownship's state (position and attitude pose the rig).
            intruders: (platform id or AirframeDimensions, state) per intruder.
            cameras: rig camera ids to render.
            post_process: apply the weather's sensor effects (contrast, blur, rain, noise).

        Returns:
            One :class:`CameraFrame` per requested camera, in order.
        """
        if self._closed:
            raise RendererError("RenderService is closed")
        ids = self.rig.active_cameras if cameras is None else tuple(int(c) for c in cameras)
        for c in ids:
            self.rig.check_camera(c)
        geos = []
        for platform, state in intruders:
            mesh = self.mesh(platform)
            geos.append(
                (
                    mesh,
                    IntruderGeometry(
                        platform=mesh.dims.name,
                        p_ned_m=np.asarray(state.p_ned, dtype=float),
                        euler_rad=np.asarray(state.euler_rad, dtype=float),
                        frontal_diagonal_m=mesh.dims.frontal_diagonal_m,
                        vertices_body_m=mesh.vertices_body_m,
                    ),
                )
            )
        frames = []
        for cam_id in ids:
            cam = self.rig.camera(cam_id)
            pose = camera_pose(cam, ownship.p_ned, ownship.euler_rad)
            frames.append(self._render_one(float(time_s), cam, pose, geos, post_process))
        return frames

    def close(self) -> None:
        """Release the render window (the service cannot render afterwards)."""
        if not self._closed:
            self._window.Finalize()
            self._closed = True

    def __enter__(self) -> RenderService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ internals

    def _render_one(
        self,
        time_s: float,
        cam: RigCamera,
        pose: CameraPose,
        geos: list[tuple[IntruderMesh, IntruderGeometry]],
        post_process: bool,
    ) -> CameraFrame:
        far = self.config.far_m
        shown = [
            (mesh, _R_ned_body(g.euler_rad), g.p_ned_m)
            for mesh, g in geos
            if np.linalg.norm(g.p_ned_m - pose.p_ned_m) <= far
        ]
        self.scene.pose_intruders(shown)
        p = pose.p_ned_m
        fwd = pose.R_ned_cam[:, 2]
        up = -pose.R_ned_cam[:, 1]
        c = self._camera
        c.SetPosition(*p)
        c.SetFocalPoint(*(p + 100.0 * fwd))
        c.SetViewUp(*up)
        c.SetClippingRange(self.config.near_m, self.config.clip_far_m)
        self.scene.follow(p)
        self._window.Render()
        k = cam.intrinsics
        # RGBA is glReadPixels' fast path (RGB is 2-3x slower on llvmpipe); the scene is grey.
        self._window.GetRGBACharPixelData(0, 0, k.width_px - 1, k.height_px - 1, 1, self._pixels, 0)
        rgba = vtk_to_numpy(self._pixels).reshape(k.height_px, k.width_px, 4)
        image = np.ascontiguousarray(rgba[::-1, :, 0])
        if post_process:
            image = self._post_process(image, time_s, cam.camera_id)
        self._frames += 1
        labels = compute_labels(
            cam,
            pose,
            [g for _, g in geos],
            self.config.near_m,
            far,
            self.config.site.ground_down_m,
            self.scene.walls,
        )
        return CameraFrame(
            camera_id=cam.camera_id, time_s=time_s, image=image, labels=labels, pose=pose
        )

    def _frame_index(self, time_s: float, camera_id: int) -> int:
        return int(round(time_s * 1000.0)) * 7919 + camera_id * 104729

    def _post_process(self, image: np.ndarray, time_s: float, camera_id: int) -> np.ndarray:
        w = self.scene.weather
        if w.contrast != 1.0:
            image = cv2.LUT(image, self._lut)
        if w.blur_sigma_px > 0.0:
            image = cv2.GaussianBlur(image, (0, 0), w.blur_sigma_px)
        idx = self._frame_index(time_s, camera_id)
        if self._rain is not None:
            shift = (idx * 37) % image.shape[0]
            image = cv2.add(image, np.roll(self._rain, shift, axis=0))
        if self._noise:
            plus, minus = self._noise[idx % len(self._noise)]
            image = cv2.subtract(cv2.add(image, plus), minus)
        return image

    @staticmethod
    def _rain_layer(rng: np.random.Generator, shape: tuple[int, int], density: float) -> np.ndarray:
        """(H, W) uint8 additive layer of faint slanted rain streaks."""
        h, w = shape
        layer = np.zeros(shape, dtype=np.uint8)
        n = int(density * h * w / 2500.0)
        x0 = rng.uniform(0, w, n)
        y0 = rng.uniform(0, h, n)
        length = rng.uniform(15.0, 45.0, n)
        bright = rng.integers(6, 20, n)
        for x, y, ln, b in zip(x0, y0, length, bright, strict=True):
            cv2.line(
                layer,
                (int(x), int(y)),
                (int(x + 0.2 * ln), int(y + ln)),
                int(b),
                1,
                cv2.LINE_AA,
            )
        return cv2.GaussianBlur(layer, (0, 0), 0.7)
