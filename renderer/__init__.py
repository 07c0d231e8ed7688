"""Offscreen renderer of the ownship's camera imagery: scene, rig, weather, labels.

Headless: VTK's EGL window on Mesa (llvmpipe) or a GPU driver, no X server. This package
sets ``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` before VTK creates a window (unless
the caller set it). The pure-numpy parts (rig, labels, weather, textures) import no VTK.

Public API: :class:`RenderService` / :class:`CameraFrame` (renderer.service),
:class:`SceneConfig` / :func:`site_layout` (renderer.scene), :class:`CameraRig` /
:class:`RigCamera` (renderer.rig), :func:`weather_preset` / :data:`PRESET_NAMES`
(renderer.weather), :class:`IntruderLabel` (renderer.labels),
:func:`render_encounter_video` (renderer.video). Imports only ``aircraft``.
"""

from __future__ import annotations

import os

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

from renderer.errors import RendererError  # noqa: E402
from renderer.labels import IntruderLabel  # noqa: E402
from renderer.rig import CameraIntrinsics, CameraRig, RigCamera  # noqa: E402
from renderer.weather import PRESET_NAMES, Weather, weather_preset  # noqa: E402

__all__ = [
    "PRESET_NAMES",
    "CameraIntrinsics",
    "CameraRig",
    "IntruderLabel",
    "RendererError",
    "RigCamera",
    "Weather",
    "weather_preset",
]
