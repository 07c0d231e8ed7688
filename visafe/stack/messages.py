"""Messages of the stack's role interfaces that :mod:`visafe.types` does not already hold.

Plain frozen dataclasses of flight-software quantities (camera frames, set-up parameters, the
avoidance's answer): no simulator type crosses a role interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visafe.control.cbf import CBFParams
from visafe.control.nominal import ActuationLimits
from visafe.fusion.states import FusionNoise
from visafe.types import CameraModel


@dataclass(frozen=True)
class CameraFrame:
    """One grayscale frame of one camera.

    Attributes:
        camera_id: camera that took it (:attr:`visafe.types.CameraModel.camera_id`).
        time_s: capture time, s.
        image: (H, W) uint8 grayscale pixels, DN (1224 x 1024 on the rig).
    """

    camera_id: int
    time_s: float
    image: np.ndarray


@dataclass(frozen=True)
class DetectorSetup:
    """What a detector is built with.

    Attributes:
        cameras: the cameras it will see frames of.
        frame_rate_hz: frame rate per camera, Hz.
        model_path: weights or model file ("" = the implementation's default).
    """

    cameras: tuple[CameraModel, ...]
    frame_rate_hz: float = 8.0
    model_path: str = ""


@dataclass(frozen=True)
class TrackerSetup:
    """What a tracker is built with.

    Attributes:
        cameras: the cameras whose image tracks it fuses.
        frame_period_s: detector frame period per camera, s.
        fusion_noise: the built-in fusion's noise parameters (None = its defaults); a
            plug-in may read the detector's angular and range noise from it.
        coast_out_of_view_s: how long the built-in fusion keeps a confirmed track that has
            left every camera's view on a constant-velocity prediction, s (0 = not at all;
            see visafe.fusion.coasting).
    """

    cameras: tuple[CameraModel, ...]
    frame_period_s: float = 1.0 / 8.0
    fusion_noise: FusionNoise | None = None
    coast_out_of_view_s: float = 0.0


@dataclass(frozen=True)
class AvoidanceSetup:
    """What an avoidance part is built with.

    Attributes:
        control_period_s: period of the control tick, s.
        limits: the ownship's actuation box of u = [v_dot m/s^2, chi_dot rad/s].
        cbf: barrier parameters of the built-in CBF-QP (None = its defaults).
        slack_weight: weight of the built-in relaxed QP's slack (see SafetyFilter).
        variant: the built-in filter's barrier, "paper" or "backup" (see SafetyFilter).
    """

    control_period_s: float = 1.0 / 50.0
    limits: ActuationLimits = ActuationLimits()
    cbf: CBFParams | None = None
    slack_weight: float = 1e6
    variant: str = "paper"


@dataclass(frozen=True)
class AvoidanceCommand:
    """The avoidance's answer for one control tick.

    Attributes:
        u_safe: (2,) certified input [v_dot m/s^2, chi_dot rad/s].
        status: what the part did, one word or "word:cause" (built-in: the SafetyFilter's
            status: "no_intruder", "inactive", "solved", "relaxed", "fail_safe:...").
        active: True when u_safe is not the nominal input as given.
        detail: the implementation's own record of the tick (built-in: the
            :class:`visafe.control.CertifiedCommand`), or None.
    """

    u_safe: np.ndarray
    status: str
    active: bool
    detail: object = None

    def finite(self) -> bool:
        """True when u_safe is a (2,) array of finite numbers."""
        u = np.asarray(self.u_safe)
        return u.shape == (2,) and all(math.isfinite(float(x)) for x in u)
