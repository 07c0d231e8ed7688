"""Renderer benchmark: camera frames per second and a memory soak.

``run(quick)`` returns rows {"benchmark", "value", "unit", "note"}:

- frames per second at 1224 x 1024 grayscale with the full scene (Nardo Airfield, scattered
  clouds, two intruders in view, sensor post-processing), rendered and read back as numpy,
  for the rig's two active cameras, plus the process CPU time per frame;
- the same without the 3-D tree lines and ground mipmaps ("lean"), and at 612 x 512;
- a simple textured plane measured in the same run (the issue's 17-18 fps reference), so
  that figures taken on a loaded machine can be compared;
- a memory soak: RSS growth over N frames (N = 10,000; 300 in quick mode), goal < 50 MB.

Run: ``python3 benchmarks/bench_renderer.py [--quick]`` from the repository root.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aircraft import AircraftState  # noqa: E402
from renderer.rig import CameraIntrinsics, CameraRig  # noqa: E402
from renderer.scene import SceneConfig, site_layout  # noqa: E402
from renderer.service import RenderService  # noqa: E402


def _load() -> str:
    with open("/proc/loadavg") as f:
        return f.read().split()[0]


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def _state(p, euler=(0.0, 0.0, 0.0), t=0.0):
    return AircraftState(
        t, np.asarray(p, float), np.zeros(3), np.asarray(euler, float), np.zeros(3)
    )


def _frame_inputs(i: int, rate_hz: float):
    t = i / rate_hz
    own = _state([-600.0 + 2.5 * i % 800.0, 10.0, -70.0], (0.05 * np.sin(t), 0.03, 0.02 * t), t)
    intr = [
        ("multirotor", _state(own.p_ned + [250.0 - (i % 100), 40.0, -5.0], (0.0, 0.0, np.pi), t)),
        ("vtol", _state(own.p_ned + [400.0, -120.0 + (i % 50), 10.0], (0.0, 0.05, 2.0), t)),
    ]
    return t, own, intr


def _fps(svc: RenderService, n: int, repeats: int = 3) -> tuple[float, float]:
    """(median frames per second of wall time, median ms of process CPU time per frame)."""
    svc.render(*_frame_inputs(0, svc.rig.rate_hz))  # warm up (shader compilation)
    cams = len(svc.rig.active_cameras)
    fps, cpu_ms = [], []
    for r in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(n):
            frames = svc.render(*_frame_inputs(r * n + i, svc.rig.rate_hz))
            assert frames[0].image.dtype == np.uint8
        fps.append(n * cams / (time.perf_counter() - t0))
        cpu_ms.append(1000.0 * (time.process_time() - c0) / (n * cams))
    return float(np.median(fps)), float(np.median(cpu_ms))


def _reference_fps(n: int) -> float:
    """Frames per second of a simple textured plane at 1224 x 1024 (the issue's reference).

    One lit plane with a 1024^2 texture, no multisampling, pixels read back as numpy: the
    scene the issue measured at 17-18 fps on this machine; measured here in the same run
    so that the full scene's figure can be compared under the same machine load.
    """
    import vtk
    from vtkmodules.util.numpy_support import numpy_to_vtk, vtk_to_numpy

    w, h = 1224, 1024
    rw = vtk.vtkRenderWindow()
    rw.SetOffScreenRendering(1)
    rw.SetMultiSamples(0)
    rw.SetSize(w, h)
    ren = vtk.vtkRenderer()
    rw.AddRenderer(ren)
    img = (np.random.default_rng(0).random((1024, 1024, 3)) * 255).astype(np.uint8)
    data = vtk.vtkImageData()
    data.SetDimensions(1024, 1024, 1)
    data.GetPointData().SetScalars(numpy_to_vtk(img.reshape(-1, 3), deep=True))
    tex = vtk.vtkTexture()
    tex.SetInputData(data)
    tex.InterpolateOn()
    plane = vtk.vtkPlaneSource()
    plane.SetOrigin(-1500, -1500, 0)
    plane.SetPoint1(1500, -1500, 0)
    plane.SetPoint2(-1500, 1500, 0)
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputConnection(plane.GetOutputPort())
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.SetTexture(tex)
    ren.AddActor(actor)
    cam = ren.GetActiveCamera()
    cam.SetPosition(0, 0, -100)
    cam.SetFocalPoint(1000, 0, -90)
    cam.SetViewUp(0, 0, -1)
    cam.SetViewAngle(48.3)
    cam.SetClippingRange(1, 9000)
    arr = vtk.vtkUnsignedCharArray()
    rw.Render()
    t0 = time.perf_counter()
    for _ in range(n):
        cam.Azimuth(0.2)
        rw.Render()
        rw.GetPixelData(0, 0, w - 1, h - 1, 1, arr, 0)
        vtk_to_numpy(arr).reshape(h, w, 3)[::-1, :, 0].copy()
    fps = n / (time.perf_counter() - t0)
    rw.Finalize()
    return fps


def run(quick: bool) -> list[dict]:
    rows = []
    ref = _reference_fps(16 if quick else 60)
    rows.append(
        {
            "benchmark": "renderer_fps_reference_plane",
            "value": round(ref, 2),
            "unit": "frames/s",
            "note": f"simple textured plane 1224 x 1024 (the issue's 17-18 fps scene), "
            f"same run; load avg {_load()}",
        }
    )
    scene = SceneConfig(weather="scattered_clouds", site=site_layout("nardo_airfield"))
    with RenderService(scene, CameraRig()) as svc:
        fps, cpu_ms = _fps(svc, 10 if quick else 40)
        rows.append(
            {
                "benchmark": "renderer_fps_1224x1024",
                "value": round(fps, 2),
                "unit": "frames/s",
                "note": f"full scene, 2 cameras, read back as numpy; {cpu_ms:.1f} ms CPU "
                f"per frame; {svc.window_class}; load avg {_load()}; goal >= 16",
            }
        )
        n_soak = 300 if quick else 10_000
        for i in range(20):
            svc.render(*_frame_inputs(i, 8.0))
        rss0 = _rss_mb()
        t0 = time.perf_counter()
        for i in range(n_soak // 2):
            svc.render(*_frame_inputs(i, 8.0))
        rss1 = _rss_mb()
        rows.append(
            {
                "benchmark": "renderer_soak_rss_growth",
                "value": round(rss1 - rss0, 1),
                "unit": "MB",
                "note": f"{n_soak} frames (2 cameras x {n_soak // 2}) in "
                f"{time.perf_counter() - t0:.0f} s, RSS {rss0:.0f} -> {rss1:.0f} MB; "
                "goal < 50 MB",
            }
        )
    lean = SceneConfig(
        weather="scattered_clouds",
        site=site_layout("nardo_airfield"),
        trees_radius_m=0.0,
        mipmap=False,
    )
    with RenderService(lean, CameraRig()) as svc:
        fps, cpu_ms = _fps(svc, 8 if quick else 30)
        rows.append(
            {
                "benchmark": "renderer_fps_1224x1024_lean",
                "value": round(fps, 2),
                "unit": "frames/s",
                "note": f"no 3-D tree lines, no ground mipmaps; {cpu_ms:.1f} ms CPU per frame",
            }
        )
    half = CameraRig(intrinsics=CameraIntrinsics().scaled(0.5))
    with RenderService(scene, half) as svc:
        fps, cpu_ms = _fps(svc, 10 if quick else 40)
        rows.append(
            {
                "benchmark": "renderer_fps_612x512",
                "value": round(fps, 2),
                "unit": "frames/s",
                "note": f"full scene, {cpu_ms:.1f} ms CPU per frame",
            }
        )
    return rows


if __name__ == "__main__":
    for row in run("--quick" in sys.argv):
        print(row)
