"""The site frame: geodetic <-> local NED at the site origin."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_A = 6378137.0  # WGS-84 semi-major axis, m
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)
FEET_PER_METRE = 1.0 / 0.3048
KNOTS_PER_MPS = 3600.0 / 1852.0


def metres_to_feet(value_m: float) -> float:
    """Convert metres to feet (for JSBSim properties)."""
    return value_m * FEET_PER_METRE


def feet_to_metres(value_ft: float) -> float:
    """Convert feet to metres."""
    return value_ft / FEET_PER_METRE


def _radii_of_curvature(lat_rad: float) -> tuple[float, float]:
    """WGS-84 meridian and prime-vertical radii of curvature at a latitude, m."""
    s2 = np.sin(lat_rad) ** 2
    meridian = _A * (1.0 - _E2) / (1.0 - _E2 * s2) ** 1.5
    normal = _A / np.sqrt(1.0 - _E2 * s2)
    return float(meridian), float(normal)


@dataclass(frozen=True)
class Site:
    """Origin of the local NED frame.

    The local frame is the flat-earth frame ArduPilot uses (``Location::get_distance_NED``):
    North and East are arc lengths scaled by the WGS-84 radii of curvature at the origin, Down
    is minus the altitude difference. It keeps "constant altitude" level, which is what JSBSim
    and ArduCopter hold, and is accurate to centimetres within a few kilometres of the origin.

    Attributes:
        name: human-readable site name.
        lat_deg: geodetic latitude, deg (north positive).
        lon_deg: geodetic longitude, deg (east positive).
        alt_m: altitude of the origin (JSBSim h-sl, ArduPilot home altitude), m.
    """

    name: str
    lat_deg: float
    lon_deg: float
    alt_m: float

    @property
    def metres_per_rad(self) -> tuple[float, float]:
        """(North metres per rad of latitude, East metres per rad of longitude) at the origin."""
        meridian, normal = _radii_of_curvature(np.radians(self.lat_deg))
        return meridian, normal * float(np.cos(np.radians(self.lat_deg)))

    def ned_to_geodetic(self, p_ned: np.ndarray) -> tuple[float, float, float]:
        """Local NED position (3,) m -> (lat_deg, lon_deg, alt_m)."""
        m_north, m_east = self.metres_per_rad
        return (
            self.lat_deg + float(np.degrees(p_ned[0] / m_north)),
            self.lon_deg + float(np.degrees(p_ned[1] / m_east)),
            self.alt_m - float(p_ned[2]),
        )

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        """(lat_deg, lon_deg, alt_m) -> local NED position (3,), m."""
        m_north, m_east = self.metres_per_rad
        return np.array([
            np.radians(lat_deg - self.lat_deg) * m_north,
            np.radians(lon_deg - self.lon_deg) * m_east,
            self.alt_m - alt_m,
        ])
