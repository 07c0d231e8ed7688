"""The card's camera rig, one definition for every perception mode.

The rig geometry is the renderer's (:class:`renderer.rig.CameraRig`: six IMX264 cameras,
1224 x 1024, f = 1142.4 px, 220 deg together, DESIGN.md section 7) with the card's active
cameras, rate and tilt; the onboard stack gets the same cameras as
:class:`visafe.types.CameraModel`.
"""

from __future__ import annotations

import dataclasses
import math

from encounters.core.cards import Card
from renderer.rig import CameraRig
from visafe.types import CameraModel

_SITE_LAYOUTS = {"Nardo Airfield": "nardo_airfield"}


def scene_config(card: Card, seed: int) -> object:
    """The renderer's SceneConfig for a card: its weather, its site's layout, a texture seed.

    Imported lazily: the scene loads VTK, which the other perception modes never need.
    """
    from renderer.scene import SceneConfig, site_layout

    layout = site_layout(_SITE_LAYOUTS.get(card.site.name, "generic"))
    return SceneConfig(weather=card.environment.weather, site=layout, seed=seed)


def card_camera_rig(card: Card) -> CameraRig:
    """The renderer's rig for the card: active cameras, perception rate, tilt."""
    return CameraRig(
        pitch_rad=math.radians(card.perception.camera_pitch_deg),
        active_cameras=tuple(card.perception.cameras),
        rate_hz=float(card.rates.perception_hz),
    )


def rig_cameras(rig: CameraRig | None = None) -> tuple[CameraModel, ...]:
    """Every camera of ``rig`` (default: the paper's six) as the onboard stack sees it."""
    rig = CameraRig() if rig is None else rig
    return tuple(CameraModel(**dataclasses.asdict(c)) for c in rig.cameras())


def camera_models(card: Card) -> tuple[CameraModel, ...]:
    """Every camera of the card's rig as the onboard stack sees it (ids 0..5)."""
    return rig_cameras(card_camera_rig(card))
