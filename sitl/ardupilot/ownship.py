"""The ArduPilot SITL ownship: ArduCopter SITL + the DroneKit adapter, as an :class:`Ownship`.

``reset(p_ned, v_ned, yaw, tick)`` cannot teleport a real autopilot, so it flies there:

1. (first reset only) start SITL with home on the ground below the run-up point, wait until
   armable, GUIDED, arm, take off to the card's altitude (-p_ned[2] above the site origin);
2. fly to the run-up point ``p_ned - v_ned * runup_s`` (``p_ned`` itself when ``|v_ned|`` is
   below 0.5 m/s) and settle there with heading ``yaw``;
3. stream ``v_ned`` (yaw rate 0) until the ownship crosses the plane through ``p_ned``
   normal to ``v_ned``; that instant (interpolated between two LOCAL_POSITION_NED samples) is
   the encounter's ``tick``. With ``runup_s = 10`` ArduCopter is within 1 % of a 10 m/s speed
   there (90 % rise in 4.6 s), and the cross-track error is that of its velocity controller.

After that the autopilot's clock is the master: ``advance_to(tick)`` waits until its
``time_boot_ms`` reaches ``t0 + (tick - tick0) / 600`` s. ``odometry().time_s`` is on the
encounter clock (``tick / 600`` at the reset tick), so it compares with the embedded ownship.
A later ``reset`` reuses the running SITL (steps 2-3 only).

SITL with its built-in physics runs free on its own clock; when the loop is slower than
``speedup`` allows, the autopilot's clock runs ahead of the loop's ticks. ``max_lag_s`` records
the largest lead seen at ``advance_to`` (a warning is logged once above 0.1 s): the cure is a
lower ``--speedup`` (or the lockstep backend, ``--autopilot ardupilot-lockstep``,
:mod:`sitl.lockstep`), never silently dropped steps.

Every :class:`OwnshipFault` closes the ownship (SITL stopped) before it propagates.
"""

from __future__ import annotations

import contextlib
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

from aircraft.geodesy import Site
from sitl.ardupilot.adapter import AdapterTimeouts, DroneKitAdapter
from sitl.ardupilot.process import (
    SitlConfig,
    SitlHome,
    SitlProcess,
    SitlProcessError,
    find_default_params,
    resolve_binary,
)
from sitl.ownship import (
    TICK_HZ,
    OwnshipFault,
    OwnshipFaultKind,
    OwnshipOdometry,
    VelocitySetpoint,
)

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class ArduPilotOwnshipConfig:
    """How to run the SITL ownship.

    Attributes:
        site: the card's site (origin of the site NED frame).
        binary: SITL binary (None: ``$VISAFE_ARDUCOPTER``).
        params_dir: directory with copter.parm and copter-hexa.parm (None: the binary's
            source tree).
        extra_param_files: more parameter files, applied after the defaults.
        instance: SITL instance (ports + 10 * instance).
        speedup: SITL ``--speedup``.
        isolation: "auto", "netns" or "loopback" (see :mod:`sitl.ardupilot.process`).
        stream_hz: LOCAL_POSITION_NED / ATTITUDE rate, Hz (>= 24).
        runup_s: run-up time at the encounter speed before the start point, s.
        land_on_close: land before stopping SITL (bounded by the take-off limits).
        timeouts: the adapter's wait limits.
        scratch_root: parent of SITL's per-run scratch directory.
    """

    site: Site
    binary: Path | None = None
    params_dir: Path | None = None
    extra_param_files: tuple[Path, ...] = ()
    instance: int = 0
    speedup: float = 1.0
    isolation: str = "auto"
    stream_hz: float = 50.0
    runup_s: float = 10.0
    land_on_close: bool = False
    timeouts: AdapterTimeouts = field(default_factory=AdapterTimeouts)
    scratch_root: Path | None = None


SLOW_DOWN_LAG_S = 0.25
"""Lag of the loop behind SITL's clock (s) above which SITL's speed-up is halved."""
SLOW_DOWN_EVERY_S = 2.0
"""Autopilot seconds between two slow-downs (SIM_SPEEDUP takes effect within a frame)."""


class SitlOwnshipBase:
    """What the SITL ownships share: firmware string, teardown, context manager, process check."""

    process: SitlProcess | None
    adapter: DroneKitAdapter | None
    _closed: bool
    _version: str | None
    _final_link_stats: dict[str, int] | None = None

    def _firmware(self) -> str:
        """The link's firmware string, else the last one it gave, else SITL's banner."""
        if self.adapter is not None:
            self._version = self.adapter.version
        if self._version is not None:
            return self._version
        banner = self.process.banner() if self.process is not None else None
        return str(banner) if banner else "ArduCopter SITL (not started)"

    def close(self) -> None:
        """Close the link and stop SITL, with each ownship's own steps around them; idempotent."""
        if self._closed:
            return
        self._closed = True
        adapter, self.adapter = self.adapter, None
        if adapter is not None:
            self._version = adapter.version
        self._before_link_closes(adapter)
        if adapter is not None:
            adapter.close()
            self._final_link_stats = adapter.link_stats()
        if self.process is not None:
            self.process.stop()
        self._after_sitl_stops()

    def link_stats(self) -> dict[str, int] | None:
        """The MAVLink link's counters, also after close; None before the link opened.

        Packets received / lost / corrupted and parameters received / expected (see
        :meth:`DroneKitAdapter.link_stats`), plus the pty relay's bytes in netns isolation.
        """
        stats = self.adapter.link_stats() if self.adapter is not None else self._final_link_stats
        if stats is None:
            return None
        stats = dict(stats)
        if self.process is not None:
            stats.update(self.process.relay_stats())
        return stats

    def _before_link_closes(self, adapter: DroneKitAdapter | None) -> None:
        """Hook: the last step while the link (None if it never opened) is still up."""

    def _after_sitl_stops(self) -> None:
        """Hook: release what outlives SITL."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _process_check(self) -> str | None:
        """None while SITL runs, else one line on how it ended (for the adapter's faults)."""
        proc = self.process
        if proc is None or proc.running():
            return None
        tail = " | ".join(proc.output()[-3:])
        return f"SITL exited (code {proc.returncode}){': ' + tail if tail else ''}"


class ArduPilotOwnship(SitlOwnshipBase):
    """ArduCopter SITL (hexa, default parameters) flown through DroneKit; an ``Ownship``."""

    def __init__(self, config: ArduPilotOwnshipConfig) -> None:
        self.config = config
        self.binary = resolve_binary(config.binary)
        self.param_files = find_default_params(self.binary, config.params_dir) + tuple(
            config.extra_param_files)
        self.process: SitlProcess | None = None
        self.adapter: DroneKitAdapter | None = None
        self._t0_ap: float | None = None
        self._tick0 = 0
        self._closed = False
        self._version: str | None = None
        self.max_lag_s = 0.0
        """Largest lead of the autopilot clock over the loop's tick at advance_to, s."""
        self.speedup = float(config.speedup)
        """SITL's current speed-up (lowered while the loop cannot keep up)."""
        self.slow_downs = 0
        self._last_slow_down_ap_s = -math.inf
        self._lag_warned = False

    # -- protocol

    @property
    def autopilot_version(self) -> str:
        """Firmware string from the autopilot's banner / AUTOPILOT_VERSION."""
        return self._firmware()

    def _start(self, p_home_ned: np.ndarray, yaw_rad: float, height_m: float) -> None:
        cfg = self.config
        lat, lon, _ = cfg.site.ned_to_geodetic(np.array([p_home_ned[0], p_home_ned[1], 0.0]))
        home = SitlHome(lat, lon, cfg.site.alt_m, math.degrees(yaw_rad) % 360.0)
        self.process = SitlProcess(SitlConfig(
            binary=self.binary, param_files=self.param_files, home=home,
            instance=cfg.instance, speedup=cfg.speedup, isolation=cfg.isolation,
            scratch_root=cfg.scratch_root))
        self.process.start()
        exposed = self.process.exposed_sockets()
        if exposed:
            _LOG.warning("SITL sockets reachable beyond this machine: %s", exposed)
        self.adapter = DroneKitAdapter(self.process.connection_string, cfg.site,
                                       stream_hz=cfg.stream_hz, timeouts=cfg.timeouts,
                                       process_check=self._process_check)
        self.adapter.connect()
        self.adapter.start_flight(height_m)

    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float, tick: int) -> None:
        """Fly to p_ned (3,) m at v_ned (3,) m/s, heading yaw_rad; that moment is tick."""
        if self._closed:
            raise OwnshipFault(OwnshipFaultKind.PROCESS_EXITED, "this ownship was closed")
        p = np.asarray(p_ned, dtype=float)
        v = np.asarray(v_ned, dtype=float)
        speed = float(np.linalg.norm(v))
        p_run = p - v * self.config.runup_s if speed >= 0.5 else p.copy()
        try:
            if self.adapter is None:
                # home is on the ground (site altitude) below the run-up point
                self._start(p_run, yaw_rad, height_m=-float(p_run[2]))
            assert self.adapter is not None
            self.adapter.goto(p_run, yaw_rad)
            if speed < 0.5:
                sample = self.adapter.sample()
                self._t0_ap = sample.t_ap_s
            else:
                self._t0_ap = self._run_up(p, v)
            self._tick0 = tick
        except SitlProcessError as err:  # SITL died or never got ready: a fault like any other
            self.close()
            raise OwnshipFault(OwnshipFaultKind.PROCESS_EXITED, str(err)) from err
        except BaseException:  # a fault, Ctrl-C or a bug: never leave SITL running
            self.close()
            raise

    def _run_up(self, p: np.ndarray, v: np.ndarray) -> float:
        """Stream v until the ownship crosses the start plane; its autopilot time, s."""
        adapter = self.adapter
        assert adapter is not None
        v_hat = v / float(np.linalg.norm(v))
        adapter.send_velocity(VelocitySetpoint(v_ned=v.copy(), yaw_rate_rad_s=0.0))
        prev = adapter.sample()
        s_prev = float((prev.p_ned - p) @ v_hat)
        t_limit = prev.t_ap_s + 3.0 * self.config.runup_s + 20.0
        dt = 1.0 / self.config.stream_hz
        while True:
            cur = adapter.wait_until(prev.t_ap_s + dt)
            s = float((cur.p_ned - p) @ v_hat)
            if s >= 0.0:
                if s == s_prev:
                    return cur.t_ap_s
                frac = -s_prev / (s - s_prev)
                return prev.t_ap_s + frac * (cur.t_ap_s - prev.t_ap_s)
            if cur.t_ap_s > t_limit:
                raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                                   f"run-up did not reach the start point within "
                                   f"{t_limit - prev.t_ap_s:.0f} s ({-s:.1f} m short)")
            prev, s_prev = cur, s

    def _ap_time(self, tick: int) -> float:
        if self._t0_ap is None:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE, "reset() was not called")
        return self._t0_ap + (tick - self._tick0) / TICK_HZ

    def send_setpoint(self, setpoint: VelocitySetpoint, tick: int) -> None:
        """Send a velocity + yaw-rate setpoint (held, and re-sent, until the next one)."""
        if self.adapter is None:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "the SITL ownship is not running")
        try:
            self.adapter.send_velocity(setpoint)
        except OwnshipFault:
            self.close()
            raise

    def advance_to(self, tick: int) -> None:
        """Wait until the autopilot clock reaches the encounter's tick."""
        if self.adapter is None:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "the SITL ownship is not running")
        target = self._ap_time(tick)
        try:
            sample = self.adapter.wait_until(target)
        except OwnshipFault:
            self.close()
            raise
        lag = sample.t_ap_s - target
        if lag > self.max_lag_s:
            self.max_lag_s = lag
            if lag > 0.1 and not self._lag_warned:
                self._lag_warned = True
                _LOG.warning("SITL runs %.2f s ahead of the encounter loop (speed-up %g too high "
                             "for this loop: lower --speedup)", lag, self.speedup)
        self._slow_down_if_behind(lag, sample.t_ap_s)

    def _slow_down_if_behind(self, lag_s: float, t_ap_s: float) -> None:
        """Halve SITL's SIM_SPEEDUP (down to 1) while the loop lags behind it.

        Acts when the lag exceeds ``SLOW_DOWN_LAG_S``, at most once per ``SLOW_DOWN_EVERY_S``
        of autopilot time: a slow perception step then slows the autopilot instead of being
        outrun by it.
        """
        if (lag_s <= SLOW_DOWN_LAG_S or self.speedup <= 1.0 or self.adapter is None
                or t_ap_s - self._last_slow_down_ap_s < SLOW_DOWN_EVERY_S):
            return
        self.speedup = max(1.0, self.speedup / 2.0)
        self._last_slow_down_ap_s = t_ap_s
        self.slow_downs += 1
        self.adapter.set_param("SIM_SPEEDUP", self.speedup)
        _LOG.warning("encounter loop %.2f s behind SITL: SIM_SPEEDUP lowered to %g", lag_s,
                     self.speedup)

    def odometry(self) -> OwnshipOdometry:
        """Return the latest state from the autopilot; time_s on the encounter clock."""
        if self.adapter is None or self._t0_ap is None:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE, "the SITL ownship is not running")
        s = self.adapter.sample()
        return OwnshipOdometry(
            time_s=self._tick0 / TICK_HZ + (s.t_ap_s - self._t0_ap),
            p_ned=s.p_ned, v_ned=s.v_ned, euler_rad=s.euler_rad, omega_body=s.omega_body)

    @property
    def autopilot_time_s(self) -> float | None:
        """The autopilot's own clock (time_boot_ms), s."""
        return None if self.adapter is None else self.adapter.autopilot_time_s

    def _before_link_closes(self, adapter: DroneKitAdapter | None) -> None:
        """Land first if the config says so."""
        if adapter is not None and self.config.land_on_close:
            with contextlib.suppress(OwnshipFault):
                adapter.land()
