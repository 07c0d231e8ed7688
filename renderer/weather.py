"""Weather and lighting presets, and the sun's position by time of day.

The camera is monochrome (IMX264 grayscale), so every colour here is a luminance in [0, 1]
(1 = the sensor's white level). Each preset changes what a detector sees: sky brightness
and gradient, sun direction and glare, cloud cover behind the targets, atmospheric
extinction (haze, fog: the contrast of a target falls as exp(-3.912 d / visibility)),
diffuse-vs-direct lighting of the targets, blur and sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.errors import RendererError

KOSCHMIEDER = 3.912  # -ln(0.02): contrast threshold 2 % at the meteorological visibility


@dataclass(frozen=True)
class Weather:
    """One weather / lighting condition.

    Attributes:
        name: preset name.
        solar_time_h: local apparent solar time, h (12 = solar noon).
        day_of_year: day of the year, 1..366 (sets the solar declination).
        cloud_cover: fraction of the sky covered by cloud, 0..1.
        cloud_luminance: luminance of the cloud tops seen from below, 0..1.
        cloud_base_m: height of the cloud layer above ground, m.
        sky_zenith: clear-sky luminance at the zenith, 0..1.
        sky_horizon: sky luminance at the horizon, 0..1; also the airlight (fog colour).
        sun_intensity: intensity of the direct sunlight on the scene, 0..1.
        ambient: diffuse (sky) light on the scene, 0..1.
        sun_glare: brightness of the glow around the sun in the sky, 0..1.
        visibility_m: meteorological visibility, m (extinction 3.912 / visibility per m).
        ground_albedo: scale of the ground texture's luminance (wet ground is darker).
        contrast: post-exposure contrast gain about mid-grey (rain on the lens < 1).
        blur_sigma_px: Gaussian blur of the image (optics, rain), px (0 = none).
        noise_sigma_dn: sensor noise standard deviation, digital numbers (0..255 scale).
        rain_streaks: density of rain streaks drawn over the image, 0..1.
    """

    name: str
    solar_time_h: float = 12.5
    day_of_year: int = 172
    cloud_cover: float = 0.0
    cloud_luminance: float = 0.95
    cloud_base_m: float = 1500.0
    sky_zenith: float = 0.55
    sky_horizon: float = 0.85
    sun_intensity: float = 0.8
    ambient: float = 0.35
    sun_glare: float = 0.3
    visibility_m: float = 40000.0
    ground_albedo: float = 1.0
    contrast: float = 1.0
    blur_sigma_px: float = 0.0
    noise_sigma_dn: float = 1.5
    rain_streaks: float = 0.0

    def __post_init__(self) -> None:
        for key in ("cloud_cover", "cloud_luminance", "sky_zenith", "sky_horizon", "rain_streaks"):
            value = getattr(self, key)
            if not 0.0 <= value <= 1.0:
                raise RendererError(f"weather {self.name!r}: {key} = {value} not in [0, 1]")
        if self.visibility_m <= 0.0:
            raise RendererError(f"weather {self.name!r}: visibility_m must be positive")
        if not 1 <= self.day_of_year <= 366:
            raise RendererError(f"weather {self.name!r}: day_of_year must be in 1..366")

    @property
    def extinction_per_m(self) -> float:
        """Atmospheric extinction coefficient beta, 1/m."""
        return KOSCHMIEDER / self.visibility_m

    @property
    def fog_luminance(self) -> float:
        """Airlight luminance (what a target fades to with distance), 0..1."""
        return self.sky_horizon


PRESETS: dict[str, Weather] = {
    w.name: w
    for w in (
        Weather("clear_noon"),
        Weather(
            "clear_morning",
            solar_time_h=8.0,
            cloud_cover=0.05,
            sky_zenith=0.48,
            sky_horizon=0.80,
            sun_intensity=0.7,
            ambient=0.3,
            sun_glare=0.4,
            visibility_m=20000.0,
        ),
        Weather(
            "low_sun",
            solar_time_h=19.2,
            sky_zenith=0.42,
            sky_horizon=0.88,
            sun_intensity=0.75,
            ambient=0.2,
            sun_glare=0.9,
            visibility_m=15000.0,
        ),
        Weather(
            "dusk",
            solar_time_h=20.6,
            sky_zenith=0.16,
            sky_horizon=0.38,
            sun_intensity=0.04,
            ambient=0.14,
            sun_glare=0.25,
            cloud_cover=0.1,
            cloud_luminance=0.3,
            visibility_m=12000.0,
            noise_sigma_dn=4.0,
        ),
        Weather(
            "overcast",
            cloud_cover=1.0,
            cloud_luminance=0.66,
            cloud_base_m=700.0,
            sky_zenith=0.66,
            sky_horizon=0.72,
            sun_intensity=0.08,
            ambient=0.55,
            sun_glare=0.0,
            visibility_m=10000.0,
            noise_sigma_dn=2.0,
        ),
        Weather("scattered_clouds", cloud_cover=0.35, visibility_m=30000.0),
        Weather(
            "broken_clouds",
            cloud_cover=0.7,
            cloud_luminance=0.85,
            cloud_base_m=1000.0,
            sun_intensity=0.6,
            ambient=0.42,
            visibility_m=20000.0,
        ),
        Weather(
            "haze",
            sky_zenith=0.62,
            sky_horizon=0.86,
            sun_intensity=0.6,
            ambient=0.45,
            sun_glare=0.5,
            visibility_m=3000.0,
        ),
        Weather(
            "light_fog",
            cloud_cover=1.0,
            cloud_luminance=0.78,
            cloud_base_m=300.0,
            sky_zenith=0.78,
            sky_horizon=0.80,
            sun_intensity=0.1,
            ambient=0.6,
            sun_glare=0.0,
            visibility_m=1200.0,
            noise_sigma_dn=2.0,
        ),
        Weather(
            "low_contrast_rain",
            cloud_cover=1.0,
            cloud_luminance=0.48,
            cloud_base_m=500.0,
            sky_zenith=0.5,
            sky_horizon=0.55,
            sun_intensity=0.05,
            ambient=0.5,
            sun_glare=0.0,
            visibility_m=2500.0,
            ground_albedo=0.75,
            contrast=0.6,
            blur_sigma_px=1.0,
            noise_sigma_dn=3.5,
            rain_streaks=0.5,
        ),
    )
}
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def weather_preset(name: str) -> Weather:
    """Return the preset ``name``; raise :class:`RendererError` listing the allowed names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise RendererError(
            f"unknown weather preset {name!r}; allowed: {', '.join(PRESET_NAMES)}"
        ) from None


def sun_direction_ned(weather: Weather, latitude_deg: float) -> np.ndarray:
    """(3,) unit vector from the scene towards the sun in NED (D negative when above horizon).

    Simple solar geometry: declination 23.44 deg sin(2 pi (284 + n) / 365), hour angle
    15 deg per hour from solar noon.
    """
    decl = np.radians(23.44) * np.sin(2.0 * np.pi * (284 + weather.day_of_year) / 365.0)
    hour_angle = np.radians(15.0 * (weather.solar_time_h - 12.0))
    lat = np.radians(latitude_deg)
    sin_el = np.sin(lat) * np.sin(decl) + np.cos(lat) * np.cos(decl) * np.cos(hour_angle)
    el = float(np.arcsin(np.clip(sin_el, -1.0, 1.0)))
    az = float(
        np.arctan2(
            -np.sin(hour_angle) * np.cos(decl),
            np.cos(lat) * np.sin(decl) - np.sin(lat) * np.cos(decl) * np.cos(hour_angle),
        )
    )
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
