"""DroneKit adapter: an ArduCopter (SITL or a MAVLink test double) flown in GUIDED mode.

The adapter connects with DroneKit (dronekit2), downloads the parameters, asks for
LOCAL_POSITION_NED and ATTITUDE at ``stream_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL), waits until
the vehicle is armable, switches to GUIDED, arms, takes off and streams
SET_POSITION_TARGET_LOCAL_NED setpoints (MAV_FRAME_LOCAL_NED; velocity + yaw rate, type mask
1479). Positions are converted between the autopilot's local frame (NED at its EKF origin,
flat earth) and the card's site frame (flat-earth NED at the site origin, see
:class:`aircraft.geodesy.Site`); both frames are North-aligned, so velocities are identical and
positions differ by the origin offset.

Clock: the autopilot's ``time_boot_ms`` (from LOCAL_POSITION_NED and ATTITUDE) is the one
clock; :meth:`DroneKitAdapter.wait_until` blocks until it reaches a given autopilot time.

Every wait has two limits: one in autopilot time and one in wall time (``wall_per_ap_s``
seconds of wall time per autopilot second plus ``wall_slack_s``), so a stalled or dead
autopilot never hangs the caller. Failures raise :class:`sitl.ownship.OwnshipFault`.

DroneKit's own ``connect(..., wait_ready=True)`` start-up has waits without a limit; the adapter
therefore connects with ``_initialize=False`` and does the start-up itself.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import dronekit
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aircraft.geodesy import Site
from sitl.ownship import OwnshipFault, OwnshipFaultKind, VelocitySetpoint

_LOG = logging.getLogger(__name__)

TYPE_MASK_VELOCITY_YAW_RATE = 1479
"""SET_POSITION_TARGET_LOCAL_NED type mask: use vx, vy, vz and yaw_rate; ignore the rest."""

TYPE_MASK_POSITION_YAW = 2552
"""SET_POSITION_TARGET_LOCAL_NED type mask: use x, y, z and yaw; ignore the rest."""

COPTER_MODE_GUIDED = 4
COPTER_MODE_LAND = 9
FRAME_CLASS_HEXA = 2


@dataclass(frozen=True)
class AdapterTimeouts:
    """Limits of every wait (autopilot-time limits in autopilot seconds, wall limits in s).

    Attributes:
        heartbeat_wall_s: first heartbeat after connecting.
        params_ap_s: the parameter download (ArduCopter SITL V4.7 needs about 30 s of
            autopilot time for its 1349 parameters: see download_parameters).
        armable_ap_s: GPS fix, EKF position and pre-arm checks (SITL: about 42 s).
        command_ack_wall_s: one COMMAND_ACK (each command is tried 3 times).
        mode_ap_s: the heartbeat showing the new mode / armed state.
        takeoff_ap_s: reaching the take-off altitude.
        goto_ap_s: base limit to reach a position (plus distance / 2 m/s).
        link_loss_wall_s: no MAVLink message at all for this long -> LINK_LOST.
        stale_ap_s: LOCAL_POSITION_NED lagging the autopilot clock by this much -> STALE_STATE.
        stale_wall_s: no LOCAL_POSITION_NED for this long while other messages still come ->
            STALE_STATE (when nothing comes at all it is LINK_LOST after link_loss_wall_s).
        wall_per_ap_s: wall seconds allowed per autopilot second in a wait.
        wall_slack_s: extra wall seconds allowed in a wait.
        keepalive_ap_s: the last velocity setpoint is re-sent when none was sent for this long
            (ArduCopter stops after GUID_TIMEOUT = 3 s without one).
    """

    heartbeat_wall_s: float = 30.0
    params_ap_s: float = 60.0
    armable_ap_s: float = 120.0
    command_ack_wall_s: float = 3.0
    mode_ap_s: float = 5.0
    takeoff_ap_s: float = 60.0
    goto_ap_s: float = 30.0
    link_loss_wall_s: float = 3.0
    stale_ap_s: float = 1.0
    stale_wall_s: float = 2.0
    wall_per_ap_s: float = 1.5
    wall_slack_s: float = 10.0
    keepalive_ap_s: float = 0.5


@dataclass(frozen=True)
class AutopilotSample:
    """One state sample from the autopilot, in the site frame.

    Attributes:
        t_ap_s: autopilot time (time_boot_ms) of the LOCAL_POSITION_NED sample, s.
        p_ned: (3,) position in the site's NED frame, m.
        v_ned: (3,) velocity, NED, m/s.
        euler_rad: (3,) roll, pitch, yaw of the latest ATTITUDE, rad.
        omega_body: (3,) body rates p, q, r of the latest ATTITUDE, rad/s.
    """

    t_ap_s: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    euler_rad: np.ndarray
    omega_body: np.ndarray


class LinkCounters:
    """Packets lost or corrupted on a MAVLink link, from what arrives (thread-safe).

    Lost: every sender (system id, component id) numbers its packets with an 8-bit ``seq``;
    a jump from ``a`` to ``b`` means ``(b - a - 1) mod 256`` packets of that sender never
    arrived (undercounted only if 256 or more in a row vanish). The same ``seq`` twice is a
    duplicate, not a loss. Corrupted: a packet pymavlink's parser could not decode (a bad CRC,
    flags that do not fit); a corrupted packet's number never arrives intact, so it counts as
    lost too. Bytes between packets that start none ("Bad prefix", one count per run) are
    counted apart as ``noise_runs``: ArduCopter prints its boot text ("Init Gyro***") on
    SERIAL0, the MAVLink port.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last_seq: dict[tuple[int, int], int] = {}
        self.received = 0
        self.lost = 0
        self.corrupted = 0
        self.duplicated = 0
        self.noise_runs = 0

    def count(self, msg: mavlink.MAVLink_message) -> None:
        """Count one message as the parser delivered it."""
        with self._lock:
            if msg.get_type() == "BAD_DATA":
                if str(getattr(msg, "reason", "")).startswith("Bad prefix"):
                    self.noise_runs += 1
                else:
                    self.corrupted += 1
                return
            source = (msg.get_srcSystem(), msg.get_srcComponent())
            seq = int(msg.get_seq())
            last = self._last_seq.get(source)
            self._last_seq[source] = seq
            self.received += 1
            if last is None:
                return
            if seq == last:
                self.duplicated += 1
            else:
                self.lost += (seq - last - 1) % 256

    def as_dict(self) -> dict[str, int]:
        """The counts (packets; noise in runs), keys prefixed ``mavlink_``; senders seen."""
        with self._lock:
            return {"mavlink_packets_received": self.received,
                    "mavlink_packets_lost": self.lost,
                    "mavlink_packets_corrupted": self.corrupted,
                    "mavlink_packets_duplicated": self.duplicated,
                    "mavlink_noise_runs": self.noise_runs,
                    "mavlink_sources": len(self._last_seq)}


def _dropped(*_args: object, **_kwargs: object) -> None:
    """Stands in for a DroneKit sender that must not send (see DroneKitAdapter.connect)."""


def _is_param_watchdog(fn: object) -> bool:
    """Whether a DroneKit loop listener is its parameter watchdog (it re-requests parameters)."""
    code = getattr(fn, "__code__", None)
    names: tuple[str, ...] = getattr(code, "co_names", ())
    return "param_request_read_send" in names and "_params_start" in names


def disable_param_watchdog(vehicle: object) -> int:
    """Switch DroneKit's parameter watchdog off for good; return the loop listeners removed.

    The watchdog (a loop listener of ``Vehicle``) sends PARAM_REQUEST_READ for up to 51 missing
    parameters every second of wall time for as long as DroneKit's bookkeeping says some are
    missing. Replacing ``master.mav.param_request_read_send`` alone does not hold: pymavlink
    replaces ``master.mav`` with a new MAVLink object when the first MAVLink 2 packet arrives
    (only in the first connection of a process: the switch then sets MAVLINK20 for the later
    ones), so in the first run of a process the watchdog went on asking all through a
    lockstep run, its requests reaching SITL at wall-clock frames: that run differed from the
    later ones by millimetres. The listener is removed from the handler's loop, and the
    sender replaced on the current MAVLink object as well.
    """
    handler = getattr(vehicle, "_handler", None)
    listeners = getattr(handler, "loop_listeners", None)
    removed = 0
    if isinstance(listeners, list):
        keep = [fn for fn in listeners if not _is_param_watchdog(fn)]
        removed = len(listeners) - len(keep)
        listeners[:] = keep
    mav = getattr(getattr(handler, "master", None), "mav", None)
    if mav is not None:
        mav.param_request_read_send = _dropped
    return removed


def version_string(flight_sw_version: int, flight_custom_version: bytes | list[int],
                   vehicle: str = "ArduCopter") -> str:
    """Firmware string from AUTOPILOT_VERSION, e.g. 'ArduCopter V4.7.0-dev (90700977)'."""
    major = (flight_sw_version >> 24) & 0xFF
    minor = (flight_sw_version >> 16) & 0xFF
    patch = (flight_sw_version >> 8) & 0xFF
    fw_type = flight_sw_version & 0xFF
    suffix = {0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc", 255: ""}.get(fw_type, "")
    raw = bytes(flight_custom_version)
    githash = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
    text = f"{vehicle} V{major}.{minor}.{patch}{suffix}"
    return f"{text} ({githash})" if githash else text


class DroneKitAdapter:
    """A GUIDED-mode ArduCopter behind a DroneKit connection.

    Args:
        connection: DroneKit connection string, e.g. ``udpin:127.0.0.1:14550``.
        site: the card's site (origin of the site NED frame).
        stream_hz: rate requested for LOCAL_POSITION_NED and ATTITUDE (>= 24), Hz.
        timeouts: wait limits.
        process_check: returns a message when the autopilot's process has exited, else None.
        resend_setpoints: re-send the last velocity setpoint when none was sent for
            ``timeouts.keepalive_ap_s`` (from DroneKit's thread, as telemetry arrives). The
            lockstep ownship turns it off: a re-send would reach SITL at a frame set by the
            wall clock, and its loop sends a setpoint every control step anyway.
    """

    def __init__(self, connection: str, site: Site, *, stream_hz: float = 50.0,
                 timeouts: AdapterTimeouts | None = None,
                 process_check: Callable[[], str | None] | None = None,
                 resend_setpoints: bool = True) -> None:
        if stream_hz < 24.0:
            raise ValueError(f"stream_hz: {stream_hz} must be >= 24 Hz")
        self.connection = connection
        self.site = site
        self.stream_hz = stream_hz
        self.timeouts = timeouts or AdapterTimeouts()
        self._process_check = process_check
        self.resend_setpoints = resend_setpoints
        self.vehicle: dronekit.Vehicle | None = None
        self._cond = threading.Condition()
        self._last_msg_wall: float | None = None
        self._t_boot_s: float | None = None  # latest autopilot time seen
        self._lpos: tuple[float, np.ndarray, np.ndarray] | None = None
        self._lpos_wall: float | None = None
        self._att: tuple[float, np.ndarray, np.ndarray] | None = None
        self._acks: dict[int, tuple[int, float]] = {}
        self._statustext: deque[str] = deque(maxlen=50)
        self._custom_mode: int | None = None
        self._armed = False
        self._system_status: int | None = None
        self._gps_fix = 0
        self._ekf_flags = 0
        self._prearm_ok: bool | None = None
        self._origin: tuple[float, float, float] | None = None  # lat, lon deg; alt m AMSL
        self._home: tuple[float, float, float] | None = None
        self._version_msg: str | None = None
        self._banner: str | None = None
        self._target_system = 1
        self._target_component = 1
        self._offset_ned = np.zeros(3)  # site NED of the autopilot's local origin
        self._last_setpoint: VelocitySetpoint | None = None
        self._last_setpoint_ap: float | None = None
        self._send_lock = threading.Lock()
        self._params: dict[str, float] = {}
        self._param_count = 0
        self._param_indices: set[int] = set()
        self.frame_class: float | None = None
        self.params_count = 0
        self.params_expected = 0
        self.link = LinkCounters()
        """Packets received, lost and corrupted on the link (see :class:`LinkCounters`)."""

    # ------------------------------------------------------------------ listeners

    def _register(self, vehicle: dronekit.Vehicle) -> None:
        vehicle.add_message_listener("*", self._on_any)
        vehicle.add_message_listener("HEARTBEAT", self._on_heartbeat)
        vehicle.add_message_listener("LOCAL_POSITION_NED", self._on_lpos)
        vehicle.add_message_listener("ATTITUDE", self._on_attitude)
        vehicle.add_message_listener("SYSTEM_TIME", self._on_system_time)
        vehicle.add_message_listener("COMMAND_ACK", self._on_ack)
        vehicle.add_message_listener("STATUSTEXT", self._on_statustext)
        vehicle.add_message_listener("SYS_STATUS", self._on_sys_status)
        vehicle.add_message_listener("GPS_RAW_INT", self._on_gps)
        vehicle.add_message_listener("EKF_STATUS_REPORT", self._on_ekf)
        vehicle.add_message_listener("GPS_GLOBAL_ORIGIN", self._on_origin)
        vehicle.add_message_listener("HOME_POSITION", self._on_home)
        vehicle.add_message_listener("AUTOPILOT_VERSION", self._on_version)
        vehicle.add_message_listener("PARAM_VALUE", self._on_param)

    def _on_any(self, _vehicle: object, _name: str, msg: mavlink.MAVLink_message) -> None:
        self.link.count(msg)
        with self._cond:
            self._last_msg_wall = time.monotonic()
            self._cond.notify_all()

    def _advance_clock(self, time_boot_ms: int) -> None:
        t = time_boot_ms / 1000.0
        if self._t_boot_s is None or t > self._t_boot_s:
            self._t_boot_s = t

    def _on_heartbeat(self, _v: object, _n: str, msg: mavlink.MAVLink_heartbeat_message) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        with self._cond:
            self._target_system = msg.get_srcSystem()
            self._target_component = msg.get_srcComponent()
            self._custom_mode = msg.custom_mode
            self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self._system_status = msg.system_status
            self._cond.notify_all()

    def _on_lpos(self, _v: object, _n: str, msg: mavlink.MAVLink_local_position_ned_message
                 ) -> None:
        with self._cond:
            t = msg.time_boot_ms / 1000.0
            self._advance_clock(msg.time_boot_ms)
            self._lpos = (t, np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz]))
            self._lpos_wall = time.monotonic()
            self._cond.notify_all()
            resend = (self.resend_setpoints and self._last_setpoint is not None
                      and self._last_setpoint_ap is not None
                      and t - self._last_setpoint_ap > self.timeouts.keepalive_ap_s)
        if resend and self._last_setpoint is not None:
            self._send_velocity(self._last_setpoint)

    def _on_attitude(self, _v: object, _n: str, msg: mavlink.MAVLink_attitude_message) -> None:
        with self._cond:
            self._advance_clock(msg.time_boot_ms)
            self._att = (msg.time_boot_ms / 1000.0,
                         np.array([msg.roll, msg.pitch, msg.yaw]),
                         np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]))
            self._cond.notify_all()

    def _on_system_time(self, _v: object, _n: str, msg: mavlink.MAVLink_system_time_message
                        ) -> None:
        with self._cond:
            self._advance_clock(msg.time_boot_ms)
            self._cond.notify_all()

    def _on_ack(self, _v: object, _n: str, msg: mavlink.MAVLink_command_ack_message) -> None:
        with self._cond:
            self._acks[msg.command] = (msg.result, time.monotonic())
            self._cond.notify_all()

    def _on_statustext(self, _v: object, _n: str, msg: mavlink.MAVLink_statustext_message
                       ) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        text = text.rstrip("\0")
        with self._cond:
            self._statustext.append(text)
            if self._banner is None and text.startswith("Ardu") and " V" in text:
                self._banner = text.strip()
            self._cond.notify_all()

    def _on_sys_status(self, _v: object, _n: str, msg: mavlink.MAVLink_sys_status_message
                       ) -> None:
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        with self._cond:
            if msg.onboard_control_sensors_present & bit:
                self._prearm_ok = bool(msg.onboard_control_sensors_health & bit)
            self._cond.notify_all()

    def _on_gps(self, _v: object, _n: str, msg: mavlink.MAVLink_gps_raw_int_message) -> None:
        with self._cond:
            self._gps_fix = msg.fix_type
            self._cond.notify_all()

    def _on_ekf(self, _v: object, _n: str, msg: mavlink.MAVLink_ekf_status_report_message
                ) -> None:
        with self._cond:
            self._ekf_flags = msg.flags
            self._cond.notify_all()

    def _on_origin(self, _v: object, _n: str, msg: mavlink.MAVLink_gps_global_origin_message
                   ) -> None:
        with self._cond:
            self._origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            self._cond.notify_all()

    def _on_home(self, _v: object, _n: str, msg: mavlink.MAVLink_home_position_message) -> None:
        with self._cond:
            self._home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            self._cond.notify_all()

    def _on_version(self, _v: object, _n: str, msg: mavlink.MAVLink_autopilot_version_message
                    ) -> None:
        with self._cond:
            self._version_msg = version_string(msg.flight_sw_version, msg.flight_custom_version)
            self._cond.notify_all()

    # ------------------------------------------------------------------ waits

    def _fault_if_dead(self, silence_is_loss: bool = True) -> None:
        """Raise LINK_LOST / PROCESS_EXITED if the autopilot is gone (call holding _cond).

        ``silence_is_loss``: no message for ``link_loss_wall_s`` of wall time is a lost link
        (not for a lockstep SITL, which is silent while the loop holds its clock).
        """
        if self._process_check is not None:
            why = self._process_check()
            if why is not None:
                raise OwnshipFault(OwnshipFaultKind.PROCESS_EXITED, why)
        handler = getattr(self.vehicle, "_handler", None)
        if handler is not None and not handler._alive:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST,
                               f"MAVLink connection closed: {handler._death_error}")
        if silence_is_loss and self._last_msg_wall is not None:
            silent = time.monotonic() - self._last_msg_wall
            if silent > self.timeouts.link_loss_wall_s:
                raise OwnshipFault(OwnshipFaultKind.LINK_LOST,
                                   f"no MAVLink message for {silent:.1f} s (wall)")

    def _wait(self, predicate: Callable[[], bool], *, what: str, kind: OwnshipFaultKind,
              ap_s: float | None, wall_s: float | None = None) -> None:
        """Wait (holding no lock on return) until predicate() holds, with both limits."""
        t = self.timeouts
        if wall_s is None:
            wall_s = (ap_s or 0.0) * t.wall_per_ap_s + t.wall_slack_s
        wall_deadline = time.monotonic() + wall_s
        with self._cond:
            ap_start = self._t_boot_s
            while True:
                self._fault_if_dead()
                if predicate():
                    return
                now_ap = self._t_boot_s
                if (ap_s is not None and ap_start is not None and now_ap is not None
                        and now_ap - ap_start > ap_s):
                    raise OwnshipFault(kind, f"{what}: not within {ap_s:g} s of autopilot time"
                                       + self._recent_text())
                if time.monotonic() > wall_deadline:
                    raise OwnshipFault(kind, f"{what}: not within {wall_s:g} s of wall time"
                                       + self._recent_text())
                if ap_start is None:
                    ap_start = self._t_boot_s
                self._cond.wait(0.05)

    def _recent_text(self) -> str:
        texts = list(self._statustext)[-3:]
        return f" (autopilot said: {' | '.join(texts)})" if texts else ""

    # ------------------------------------------------------------------ sending

    def _mav(self) -> mavlink.MAVLink:
        if self.vehicle is None:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "not connected")
        return self.vehicle.message_factory

    def _send(self, msg: mavlink.MAVLink_message) -> None:
        if self.vehicle is None:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "not connected")
        with self._send_lock:
            self.vehicle.send_mavlink(msg)

    def set_param(self, name: str, value: float) -> None:
        """Send PARAM_SET for one float parameter (no wait for the echo; SITL applies it at once)."""
        msg = self._mav().param_set_encode(0, 0, name.encode("ascii"), float(value),
                                           mavlink.MAV_PARAM_TYPE_REAL32)
        self._send(msg)

    def _ack_after(self, command: int, sent: float) -> Callable[[], bool]:
        """Return a predicate: a COMMAND_ACK for command arrived after wall time sent."""
        return lambda: command in self._acks and self._acks[command][1] >= sent

    def command(self, command: int, params: tuple[float, ...], *, what: str,
                kind: OwnshipFaultKind, attempts: int = 3) -> int:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK; returns MAV_RESULT.

        Raises:
            OwnshipFault: no ack after ``attempts`` tries (kind), or the link is gone.
        """
        p = (tuple(float(x) for x in params) + (0.0,) * 7)[:7]
        for confirmation in range(attempts):
            sent = time.monotonic()
            with self._cond:
                self._acks.pop(command, None)
            acked = self._ack_after(command, sent)
            msg = self._mav().command_long_encode(self._target_system, self._target_component,
                                                  command, confirmation, *p)
            self._send(msg)
            try:
                self._wait(acked,
                           what=f"{what} ack", kind=kind, ap_s=None,
                           wall_s=self.timeouts.command_ack_wall_s)
            except OwnshipFault as fault:
                if fault.kind in (OwnshipFaultKind.LINK_LOST, OwnshipFaultKind.PROCESS_EXITED):
                    raise
                continue
            with self._cond:
                return self._acks[command][0]
        raise OwnshipFault(kind, f"{what}: no COMMAND_ACK after {attempts} tries"
                           + self._recent_text())

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for one message (rate_hz <= 0 stops it)."""
        interval_us = -1 if rate_hz <= 0 else round(1e6 / rate_hz)
        result = self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us),
                              what=f"message interval {msg_id}",
                              kind=OwnshipFaultKind.STALE_STATE)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                               f"autopilot refused message interval for {msg_id} ({result})")

    def stop_data_streams(self) -> None:
        """REQUEST_DATA_STREAM (all streams, stop): no more classic streams (SYS_STATUS, ...).

        Fire and forget (no ack); ArduCopter does not save stream rates it is sent. It resets
        every stream message's interval, LOCAL_POSITION_NED's and ATTITUDE's too: set those
        again afterwards (:meth:`set_message_interval`, acked: by then this was handled too).
        """
        self._send(self._mav().request_data_stream_encode(
            self._target_system, self._target_component, mavlink.MAV_DATA_STREAM_ALL, 0, 0))

    def request_message(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE (fire and forget: the reply is the message itself)."""
        msg = self._mav().command_long_encode(self._target_system, self._target_component,
                                              mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id,
                                              0, 0, 0, 0, 0, 0)
        self._send(msg)

    # ------------------------------------------------------------------ start-up

    def connect(self) -> None:
        """Connect, wait until armable, download the parameters, set up the streams.

        Raises:
            OwnshipFault: LINK_LOST (no heartbeat / parameters), NOT_ARMABLE, STALE_STATE.
        """
        t = self.timeouts
        try:
            vehicle = dronekit.connect(self.connection, _initialize=False, source_system=255,
                                       source_component=190)
        except Exception as err:  # dronekit raises bare exceptions on a bad address
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST,
                               f"cannot open {self.connection}: {err}") from err
        vehicle._heartbeat_error = 0  # the adapter detects link loss itself (no thread death)
        # undecodable bytes as BAD_DATA messages (counted: LinkCounters), not exceptions that
        # DroneKit swallows
        # (on the mavfile too: pymavlink replaces ``master.mav`` when the first MAVLink 2
        # packet arrives, copying only the mavfile's robust_parsing)
        vehicle._handler.master.robust_parsing = True
        vehicle._handler.master.mav.robust_parsing = True
        # DroneKit's own parameter watchdog asks for up to 51 missing parameters at a time,
        # on its wall clock, for as long as its bookkeeping (reset whenever the count changes)
        # says some are missing; the adapter keeps its own and asks at a pace ArduPilot can
        # answer (its request queue holds 20 and drops the rest): DroneKit's is switched off
        disable_param_watchdog(vehicle)
        self.vehicle = vehicle
        port = getattr(vehicle._handler.master, "port", None)
        if isinstance(port, socket.socket):  # bursts (parameters at speed-up 10) must not drop
            for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
                if opt is not None:
                    with contextlib.suppress(OSError):
                        port.setsockopt(socket.SOL_SOCKET, opt, 8 * 1024 * 1024)
                        break
        self._register(vehicle)
        vehicle._handler.start()
        self._wait(lambda: self._custom_mode is not None, what="first heartbeat",
                   kind=OwnshipFaultKind.LINK_LOST, ap_s=None, wall_s=t.heartbeat_wall_s)
        disable_param_watchdog(vehicle)  # master.mav may be a new object by now (see there)
        vehicle._handler.target_system = self._target_system
        vehicle._heartbeat_system = self._target_system
        # the classic streams (SYS_STATUS, GPS_RAW_INT, EKF_STATUS_REPORT, ...) at 4 Hz, then the
        # state messages at stream_hz (an interval set after the stream request wins)
        self._send(self._mav().request_data_stream_encode(
            self._target_system, self._target_component, mavlink.MAV_DATA_STREAM_ALL, 4, 1))
        # the clock starts with ATTITUDE; LOCAL_POSITION_NED only once the EKF has an origin
        self._wait(lambda: self._t_boot_s is not None, what="first ATTITUDE (autopilot clock)",
                   kind=OwnshipFaultKind.STALE_STATE, ap_s=None, wall_s=t.heartbeat_wall_s)
        # ArduCopter SITL streams its parameters slowly and stalls while it is still booting
        # (EKF origin, GPS): download once it is armable, before the fast streams start
        self.wait_armable()
        self.download_parameters()
        self.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.stream_hz)
        self.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, self.stream_hz)
        self.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _on_param(self, _v: object, _n: str, msg: mavlink.MAVLink_param_value_message) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode()
        with self._cond:
            self._params[name.rstrip("\0")] = float(msg.param_value)
            if msg.param_index != 65535:  # 65535: an unsolicited update, not part of a list
                if msg.param_count != self._param_count:
                    # the count changes while ArduPilot boots: keep what fits the new count
                    self._param_count = int(msg.param_count)
                    self._param_indices = {i for i in self._param_indices
                                           if i < self._param_count}
                if msg.param_index < self._param_count:
                    self._param_indices.add(int(msg.param_index))
            self._cond.notify_all()

    PARAM_FILL_PERIOD_AP_S = 0.05
    """Autopilot time between two batches of by-index parameter requests, s."""
    PARAM_FILL_BATCH = 10
    """Parameters asked for by index per batch (ArduPilot queues 20 requests, drops more)."""
    PARAM_RETRY_AP_S = 1.0
    """Autopilot time after which a requested parameter that did not come is asked again, s."""

    def download_parameters(self) -> None:
        """Fetch all parameters: PARAM_REQUEST_LIST, and the missing ones by index; FRAME_CLASS.

        ArduCopter streams the list slowly (measured on SITL V4.7.0-dev: about 12 parameters
        per second of autopilot time, 1349 in about 110 s, whatever the link: the stream is
        paced by ArduPilot, and no packet was lost on the way) but answers PARAM_REQUEST_READ
        from its IO loop at hundreds per second. So, once the count is known, the adapter
        asks for the missing indices itself, PARAM_FILL_BATCH every PARAM_FILL_PERIOD_AP_S of
        autopilot time, from the highest index down (the list comes up from 0: the two meet
        without asking twice), each again after PARAM_RETRY_AP_S if it did not come; all paced
        in autopilot time, so a speed-up changes nothing. Its bookkeeping is by index with
        the latest count (the count grows while ArduCopter boots).
        """
        last_list = -math.inf  # wall time of the last PARAM_REQUEST_LIST
        last_fill = -math.inf  # autopilot time of the last batch
        asked: dict[int, float] = {}  # index -> autopilot time it was last asked for

        def loaded() -> bool:
            nonlocal last_list, last_fill
            got = len(self._param_indices)
            count = self._param_count
            if count == 0:
                now = time.monotonic()
                if now - last_list > 2.0:
                    self._send(self._mav().param_request_list_encode(self._target_system,
                                                                     self._target_component))
                    last_list = now
                return False
            if got >= count:
                return True
            t_ap = self._t_boot_s
            if t_ap is not None and t_ap - last_fill >= self.PARAM_FILL_PERIOD_AP_S:
                last_fill = t_ap
                batch = []
                for index in range(count - 1, -1, -1):
                    if index in self._param_indices:
                        continue
                    if t_ap - asked.get(index, -math.inf) < self.PARAM_RETRY_AP_S:
                        continue
                    batch.append(index)
                    if len(batch) >= self.PARAM_FILL_BATCH:
                        break
                for index in batch:
                    asked[index] = t_ap
                    self._send(self._mav().param_request_read_encode(
                        self._target_system, self._target_component, b"", index))
            return False

        try:
            self._wait(loaded, what="parameter download", kind=OwnshipFaultKind.LINK_LOST,
                       ap_s=self.timeouts.params_ap_s)
        except OwnshipFault as fault:
            if fault.kind is not OwnshipFaultKind.LINK_LOST or not self._param_indices:
                raise OwnshipFault(fault.kind, f"{fault} [{len(self._param_indices)} of "
                                   f"{self._param_count} parameters received]") from fault
            # flying does not need every parameter: go on with what came
            _LOG.warning("parameter download incomplete: %d of %d received",
                         len(self._param_indices), self._param_count)
        self.params_expected = self._param_count
        self.params_count = len(self._param_indices)
        if "FRAME_CLASS" not in self._params:
            self._send(self._mav().param_request_read_encode(
                self._target_system, self._target_component, b"FRAME_CLASS", -1))
            with contextlib.suppress(OwnshipFault):
                self._wait(lambda: "FRAME_CLASS" in self._params, what="FRAME_CLASS",
                           kind=OwnshipFaultKind.LINK_LOST, ap_s=None, wall_s=1.0)
        self.frame_class = self._params.get("FRAME_CLASS")
        if self.frame_class is not None and int(self.frame_class) != FRAME_CLASS_HEXA:
            _LOG.warning("FRAME_CLASS is %s, not 2 (hexa): check the --defaults files",
                         self.frame_class)

    def parameter(self, name: str) -> float | None:
        """Return a downloaded parameter's value (None if unknown)."""
        with self._cond:
            return self._params.get(name)

    def armable(self) -> bool:
        """Return True once armable.

        That is: state flowing (LOCAL_POSITION_NED), GPS 3D fix, EKF absolute horizontal
        position, and the pre-arm checks passed (SYS_STATUS bit, where reported).
        """
        return (self._lpos is not None
                and self._system_status not in (None, mavlink.MAV_STATE_BOOT,
                                                mavlink.MAV_STATE_UNINIT)
                and self._gps_fix >= 3
                and bool(self._ekf_flags & mavlink.EKF_PRED_POS_HORIZ_ABS)
                and bool(self._ekf_flags & mavlink.EKF_POS_HORIZ_ABS)
                and self._prearm_ok is not False)

    def wait_armable(self) -> None:
        """Wait until armable (SITL: about 42 s of autopilot time after boot)."""
        self._wait(self.armable, what="armable state", kind=OwnshipFaultKind.NOT_ARMABLE,
                   ap_s=self.timeouts.armable_ap_s)

    def resolve_origin(self) -> np.ndarray:
        """Site NED (3,) m of the autopilot's local origin (EKF origin; home as fallback)."""
        deadline = time.monotonic() + 3.0
        while self._origin is None and time.monotonic() < deadline:
            self.request_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            with contextlib.suppress(OwnshipFault):
                self._wait(lambda: self._origin is not None, what="GPS_GLOBAL_ORIGIN",
                           kind=OwnshipFaultKind.STALE_STATE, ap_s=None, wall_s=0.5)
        with self._cond:
            origin = self._origin or self._home
        if origin is None:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                               "the autopilot reports neither GPS_GLOBAL_ORIGIN nor HOME_POSITION")
        self._offset_ned = self.site.geodetic_to_ned(*origin)
        return self._offset_ned.copy()

    def set_mode(self, custom_mode: int, name: str) -> None:
        """Switch flight mode (MAV_CMD_DO_SET_MODE) and wait for the heartbeat to show it."""
        result = self.command(mavlink.MAV_CMD_DO_SET_MODE,
                              (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode),
                              what=f"mode {name}", kind=OwnshipFaultKind.MODE_REFUSED)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise OwnshipFault(OwnshipFaultKind.MODE_REFUSED,
                               f"autopilot refused mode {name} (MAV_RESULT {result})"
                               + self._recent_text())
        self._wait(lambda: self._custom_mode == custom_mode, what=f"heartbeat in mode {name}",
                   kind=OwnshipFaultKind.MODE_REFUSED, ap_s=self.timeouts.mode_ap_s)

    def arm(self) -> None:
        """Arm the motors (MAV_CMD_COMPONENT_ARM_DISARM) and wait for the armed heartbeat."""
        result = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), what="arm",
                              kind=OwnshipFaultKind.ARM_REFUSED)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise OwnshipFault(OwnshipFaultKind.ARM_REFUSED,
                               f"autopilot refused to arm (MAV_RESULT {result})"
                               + self._recent_text())
        self._wait(lambda: self._armed, what="armed heartbeat",
                   kind=OwnshipFaultKind.ARM_REFUSED, ap_s=self.timeouts.mode_ap_s)

    def takeoff(self, height_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to height_m above home; wait until 95 % of it is reached."""
        result = self.command(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, height_m),
                              what="takeoff", kind=OwnshipFaultKind.MODE_REFUSED)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise OwnshipFault(OwnshipFaultKind.MODE_REFUSED,
                               f"autopilot refused takeoff (MAV_RESULT {result})"
                               + self._recent_text())

        def high_enough() -> bool:
            return self._lpos is not None and -self._lpos[1][2] >= 0.95 * height_m

        self._wait(high_enough, what=f"takeoff to {height_m:g} m",
                   kind=OwnshipFaultKind.STALE_STATE, ap_s=self.timeouts.takeoff_ap_s)

    def start_flight(self, height_m: float) -> None:
        """Armable -> GUIDED -> armed -> take-off to height_m above home."""
        self.wait_armable()
        self.resolve_origin()
        self.set_mode(COPTER_MODE_GUIDED, "GUIDED")
        self.arm()
        self.takeoff(height_m)

    # ------------------------------------------------------------------ flying

    def send_position(self, p_ned: np.ndarray, yaw_rad: float) -> None:
        """Send a GUIDED position + yaw target (site NED (3,) m)."""
        p_local = np.asarray(p_ned, dtype=float) - self._offset_ned
        with self._cond:
            self._last_setpoint = None  # a position target does not time out
            t_ms = int((self._t_boot_s or 0.0) * 1000)
        self._send(self._mav().set_position_target_local_ned_encode(
            t_ms, self._target_system, self._target_component, mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POSITION_YAW, *p_local, 0, 0, 0, 0, 0, 0, yaw_rad, 0))

    def _send_velocity(self, setpoint: VelocitySetpoint) -> None:
        v = np.asarray(setpoint.v_ned, dtype=float)
        with self._cond:
            t_ap = self._t_boot_s or 0.0
            self._last_setpoint = setpoint
            self._last_setpoint_ap = t_ap
        self._send(self._mav().set_position_target_local_ned_encode(
            int(t_ap * 1000), self._target_system, self._target_component,
            mavlink.MAV_FRAME_LOCAL_NED, TYPE_MASK_VELOCITY_YAW_RATE, 0, 0, 0,
            float(v[0]), float(v[1]), float(v[2]), 0, 0, 0, 0, float(setpoint.yaw_rate_rad_s)))

    def send_velocity(self, setpoint: VelocitySetpoint, *, silence_is_loss: bool = True) -> None:
        """Send a GUIDED velocity + yaw-rate setpoint (re-sent every keepalive_ap_s).

        ``silence_is_loss=False`` (lockstep): a link silent in wall time is no fault, since
        SITL sends nothing while the encounter loop holds its clock (a slow perception step).
        """
        with self._cond:
            self._fault_if_dead(silence_is_loss)
        self._send_velocity(setpoint)

    def goto(self, p_ned: np.ndarray, yaw_rad: float, *, tol_m: float = 1.0,
             tol_v: float = 0.5, tol_yaw_rad: float = math.radians(5.0)) -> None:
        """Fly to a site-NED position (3,) m and heading; wait until settled there."""
        target = np.asarray(p_ned, dtype=float)
        distance = float(np.linalg.norm(self.sample().p_ned - target))
        last_sent = 0.0

        def there() -> bool:
            nonlocal last_sent
            if time.monotonic() - last_sent > 1.0:  # re-send: a lost datagram must not stall
                last_sent = time.monotonic()
                self.send_position(target, yaw_rad)
            if self._lpos is None or self._att is None:
                return False
            p = self._lpos[1] + self._offset_ned
            dyaw = (self._att[1][2] - yaw_rad + math.pi) % (2 * math.pi) - math.pi
            return (float(np.linalg.norm(p - target)) < tol_m
                    and float(np.linalg.norm(self._lpos[2])) < tol_v and abs(dyaw) < tol_yaw_rad)

        self._wait(there, what=f"reaching {np.round(target, 1).tolist()}",
                   kind=OwnshipFaultKind.STALE_STATE,
                   ap_s=self.timeouts.goto_ap_s + distance / 2.0)

    def land(self) -> None:
        """Switch to LAND and wait until disarmed (limits as for take-off)."""
        self._last_setpoint = None
        self.set_mode(COPTER_MODE_LAND, "LAND")
        self._wait(lambda: not self._armed, what="landing", kind=OwnshipFaultKind.STALE_STATE,
                   ap_s=self.timeouts.takeoff_ap_s)

    # ------------------------------------------------------------------ state

    @property
    def autopilot_time_s(self) -> float | None:
        """Latest autopilot time (time_boot_ms) seen, s."""
        with self._cond:
            return self._t_boot_s

    def sample(self) -> AutopilotSample:
        """Return the latest state in the site frame (raises STALE_STATE if none yet)."""
        with self._cond:
            if self._lpos is None or self._att is None:
                raise OwnshipFault(OwnshipFaultKind.STALE_STATE, "no state received yet")
            t, p, v = self._lpos
            _, euler, omega = self._att
            return AutopilotSample(t, p + self._offset_ned, v.copy(), euler.copy(), omega.copy())

    def wait_until(self, t_ap_s: float) -> AutopilotSample:
        """Block until the autopilot clock reaches t_ap_s; return the latest sample.

        Raises:
            OwnshipFault: LINK_LOST, PROCESS_EXITED, or STALE_STATE when LOCAL_POSITION_NED
                stops while the clock or the link goes on.
        """
        t = self.timeouts

        def reached() -> bool:
            if self._t_boot_s is None or self._lpos is None:
                return False
            if self._t_boot_s - self._lpos[0] > t.stale_ap_s:
                raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                                   f"LOCAL_POSITION_NED is {self._t_boot_s - self._lpos[0]:.2f} s "
                                   "behind the autopilot clock")
            now_wall = time.monotonic()
            if (self._lpos_wall is not None and now_wall - self._lpos_wall > t.stale_wall_s
                    and self._last_msg_wall is not None and now_wall - self._last_msg_wall < 0.5):
                # other messages still come: the state stream alone stopped (else: link loss)
                raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                                   f"no LOCAL_POSITION_NED for {t.stale_wall_s:g} s (wall)")
            return self._lpos[0] >= t_ap_s

        with self._cond:
            now = self._t_boot_s or 0.0
        self._wait(reached, what=f"autopilot time {t_ap_s:.3f} s",
                   kind=OwnshipFaultKind.STALE_STATE, ap_s=max(0.0, t_ap_s - now) + t.stale_ap_s)
        return self.sample()

    @property
    def version(self) -> str:
        """Firmware name and version ('ArduCopter V4.7.0-dev (90700977)' or 'unknown')."""
        with self._cond:
            return self._banner or self._version_msg or "ArduCopter (version unknown)"

    def stop_gcs_heartbeats(self) -> None:
        """Stop DroneKit's GCS HEARTBEAT (one per second of wall time) for good.

        For the lockstep SITL: a message written at a wall-clock instant reaches SITL at a
        frame that differs from run to run. ArduCopter needs no GCS heartbeat to fly GUIDED
        (the GCS failsafe, FS_GCS_ENABLE, is off in ArduPilot's copter defaults).
        """
        if self.vehicle is not None:
            self.vehicle._heartbeat_lastsent = math.inf  # DroneKit sends when now - this > 1 s

    def link_stats(self) -> dict[str, int]:
        """The link's packet counts (:class:`LinkCounters`) and the parameters received / expected."""
        stats = self.link.as_dict()
        with self._cond:
            stats["params_received"] = len(self._param_indices)
            stats["params_expected"] = self._param_count
        return stats

    def statustexts(self) -> list[str]:
        """Return the last STATUSTEXT lines received."""
        with self._cond:
            return list(self._statustext)

    def close(self) -> None:
        """Stop re-sending setpoints and close the DroneKit connection (bounded in time)."""
        self._last_setpoint = None
        vehicle, self.vehicle = self.vehicle, None
        if vehicle is None:
            return
        closer = threading.Thread(target=vehicle.close, name="dronekit-close", daemon=True)
        closer.start()
        closer.join(timeout=3.0)
        if closer.is_alive():
            _LOG.warning("DroneKit connection did not close within 3 s; abandoning it")
