"""A fake ArduCopter speaking MAVLink over loopback UDP (test double for the DroneKit adapter).

It connects like SITL's ``--serial0 udpclient:127.0.0.1:PORT`` does (or opens a pty like
``--serial0 uart:/dev/pts/N``) and answers what the
adapter needs: heartbeats (ArduCopter custom modes), the parameter protocol, COMMAND_LONG
with COMMAND_ACKs (message interval, request message, mode, arm, takeoff, land), streams of
SYS_STATUS / GPS_RAW_INT / EKF_STATUS_REPORT, LOCAL_POSITION_NED and ATTITUDE at the requested
intervals, on a time_boot_ms clock that runs ``speedup`` times faster than the wall clock.
It flies a point mass (the lag integrated exactly, late messages carrying the state of their
stamp, so a loaded machine delays it but does not bend its track): velocity setpoints
(type mask 1479) with a first-order lag and GUID_TIMEOUT (3 s); position targets; take-off
climbs at 2.5 m/s.

Fault switches: ``refuse_mode``, ``refuse_arm``, ``armable_after_s`` (None: never),
``silent`` (stop sending anything: link loss), ``freeze_position`` (LOCAL_POSITION_NED stops
while the rest goes on), ``drop_next`` / ``corrupt_next`` (the next N packets are numbered
but not sent / sent with a payload byte flipped: a lossy link), ``die_on_velocity`` /
``die_on_interval`` (the process SIGKILLs itself at the first velocity setpoint / the first
SET_MESSAGE_INTERVAL: SITL killed after boot, before the encounter's first control step),
``list_limit`` (PARAM_REQUEST_LIST streams only the first N parameters, as a slow ArduCopter
does in the time given; PARAM_REQUEST_READ by index still answers any).
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
import tty
from dataclasses import dataclass, field

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav


class MavTty(mavutil.mavfile):
    """A pymavlink link over a tty path (pyserial is not installed), e.g. SITL's pty."""

    def __init__(self, path: str) -> None:
        fd = os.open(path, os.O_RDWR | os.O_NONBLOCK | os.O_NOCTTY)
        tty.setraw(fd)
        mavutil.mavfile.__init__(self, fd, path, source_system=1, source_component=1)

    def recv(self, n: int | None = None) -> bytes:
        try:
            return os.read(self.fd, n or 4096)
        except (BlockingIOError, OSError):
            return b""

    def write(self, buf: bytes) -> None:
        view = memoryview(buf)
        deadline = time.monotonic() + 1.0  # a serial port that takes nothing for 1 s: give up
        while view and time.monotonic() < deadline:
            try:
                view = view[os.write(self.fd, view):]
            except BlockingIOError:
                time.sleep(0.0005)
            except OSError:
                return

    def close(self) -> None:
        os.close(self.fd)


GUIDED = 4
LAND = 9
VELOCITY_LAG_S = 0.5  # the point mass's first-order velocity lag, s
STABILIZE = 0


@dataclass
class Received:
    """What the fake saw from the adapter."""

    setpoints: list[tuple[float, int, int, tuple[float, ...]]] = field(default_factory=list)
    intervals: dict[int, float] = field(default_factory=dict)
    commands: list[int] = field(default_factory=list)
    param_list_requests: int = 0
    stream_requests: int = 0
    stream_stops: int = 0
    """REQUEST_DATA_STREAM messages with start_stop 0 (streams stopped)."""


class FakeArduCopter:
    """The fake autopilot; ``start()`` runs it on a thread, ``stop()`` ends it."""

    def __init__(self, device: int | str, *, speedup: float = 10.0,
                 armable_after_s: float | None = 5.0,
                 refuse_mode: bool = False, refuse_arm: bool = False, n_params: int = 40,
                 origin: tuple[float, float, float] = (40.5834, -79.8998, 300.0)) -> None:
        if isinstance(device, int):
            device = f"udpout:127.0.0.1:{device}"
        self.device = device
        self.speedup = speedup
        self.armable_after_s = armable_after_s
        self.refuse_mode = refuse_mode
        self.refuse_arm = refuse_arm
        self.silent = False
        self.freeze_position = False
        self.drop_next = 0
        self.corrupt_next = 0
        self.die_on_velocity = False
        self.die_on_interval = False
        self.list_limit: int | None = None
        self.origin = origin
        self.params = {f"FAKE_P{i:03d}": float(i) for i in range(n_params - 3)}
        self.params.update({"FRAME_CLASS": 2.0, "FRAME_TYPE": 1.0, "GUID_TIMEOUT": 3.0})
        self.rx = Received()
        self.lock = threading.Lock()
        self.mode = STABILIZE
        self.armed = False
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.v_target = np.zeros(3)
        self.p_target: np.ndarray | None = None
        self.yaw_target: float | None = None
        self.last_velocity_sp_ap = -1e9
        self.takeoff_alt: float | None = None
        if device.startswith("/dev/"):
            self._conn = MavTty(device)
        else:
            self._conn = mavutil.mavlink_connection(device, source_system=1, source_component=1,
                                                    dialect="ardupilotmega")
            host, port = device.split(":")[1:]
            self._conn.port.connect((host, int(port)))  # like SITL's udpclient: connected
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-arducopter", daemon=True)
        self._t0 = time.monotonic()
        self._next: dict[str, float] = {}
        self.intervals_s = {"LOCAL_POSITION_NED": 0.25, "ATTITUDE": 0.25}

    # -- time

    def t_ap(self) -> float:
        """Autopilot time since boot, s."""
        return (time.monotonic() - self._t0) * self.speedup

    def ms(self) -> int:
        """Autopilot time since boot, ms."""
        return int(self.t_ap() * 1000)

    def start(self) -> FakeArduCopter:
        """Run it (returns self)."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """End it and close its socket."""
        self._stop.set()
        self._thread.join(timeout=5)
        self._conn.close()

    # -- loop

    def _due(self, key: str, period_ap_s: float) -> bool:
        t = self.t_ap()
        if t >= self._next.get(key, 0.0):
            self._next[key] = t + period_ap_s
            return True
        return False

    def _run(self) -> None:
        last = self.t_ap()
        while not self._stop.is_set():
            while True:
                msg = self._conn.recv_match(blocking=False)
                if msg is None:
                    break
                self._handle(msg)
            t = self.t_ap()
            self._physics(t - last, t)
            last = t
            if not self.silent:
                self._send_streams()
            time.sleep(0.002)

    def _send(self, msg: mav.MAVLink_message) -> None:
        if self.silent:
            return
        m = self._conn.mav
        if self.drop_next > 0 or self.corrupt_next > 0:
            buf = bytearray(msg.pack(m))  # numbered with the next seq, as a sent one would be
            m.seq = (m.seq + 1) % 256
            if self.drop_next > 0:
                self.drop_next -= 1
                return
            self.corrupt_next -= 1
            buf[10] ^= 0x5A  # a payload byte (MAVLink 2 header: 10 bytes): the CRC fails
            self._conn.write(bytes(buf))
            return
        m.send(msg)

    def _armable(self) -> bool:
        return self.armable_after_s is not None and self.t_ap() >= self.armable_after_s

    def _send_streams(self) -> None:
        m = self._conn.mav
        if self._due("HEARTBEAT", 1.0):
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
            self._send(m.heartbeat_encode(mav.MAV_TYPE_HEXAROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                          base, self.mode, status))
        if self._due("SLOW", 0.25):
            prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
            health = prearm if self._armable() else 0
            self._send(m.sys_status_encode(prearm, prearm, health, 0, 12000, 0, 100, 0, 0, 0, 0,
                                           0, 0))
            self._send(m.gps_raw_int_encode(self.ms() * 1000, 3 if self._armable() else 1,
                                            0, 0, 0, 100, 100, 0, 0, 10))
            flags = (mav.EKF_ATTITUDE | mav.EKF_POS_HORIZ_ABS | mav.EKF_PRED_POS_HORIZ_ABS
                     if self._armable() else mav.EKF_ATTITUDE)
            self._send(m.ekf_status_report_encode(flags, 0, 0, 0, 0, 0))
        # the state streams keep their rate even when this loop is late: catch up, stamped
        for name in ("LOCAL_POSITION_NED", "ATTITUDE"):
            period = self.intervals_s[name]
            t = self.t_ap()
            nxt = self._next.get(name, 0.0)
            if t - nxt > 1.0:  # far behind (start, interval change): restart the schedule
                nxt = t
            while nxt <= t:
                stamp = int(nxt * 1000)
                nxt += period
                if name == "ATTITUDE":
                    self._send(m.attitude_encode(stamp, 0.0, -0.03 * self.v[0], self.yaw, 0.0,
                                                 0.0, self.yaw_rate))
                elif not self.freeze_position:
                    # a late message carries the position of its stamp, not of now
                    p_at_stamp = self.p - self.v * (t - stamp * 1e-3)
                    self._send(m.local_position_ned_encode(stamp, *p_at_stamp, *self.v))
            self._next[name] = nxt

    def _physics(self, dt: float, t: float) -> None:
        if dt <= 0:
            return
        with self.lock:
            if not self.armed:
                self.v[:] = 0.0
                return
            if self.takeoff_alt is not None:
                target = np.array([self.p[0], self.p[1], -self.takeoff_alt])
                v_cmd = np.clip((target - self.p) * 1.0, -2.5, 2.5)
                if abs(self.p[2] + self.takeoff_alt) < 0.05:
                    self.takeoff_alt = None
            elif self.mode == LAND:
                v_cmd = np.array([0.0, 0.0, 1.5])
                if self.p[2] >= 0.0:
                    self.p[2] = 0.0
                    self.armed = False
                    v_cmd = np.zeros(3)
            elif self.p_target is not None:
                err = self.p_target - self.p
                v_cmd = err * 1.0
                n = float(np.linalg.norm(v_cmd))
                if n > 5.0:
                    v_cmd *= 5.0 / n
                if self.yaw_target is not None:
                    dyaw = (self.yaw_target - self.yaw + math.pi) % (2 * math.pi) - math.pi
                    self.yaw += float(np.clip(dyaw, -1.0 * dt, 1.0 * dt))
            else:
                if t - self.last_velocity_sp_ap > 3.0:  # GUID_TIMEOUT
                    self.v_target[:] = 0.0
                    self.yaw_rate = 0.0
                v_cmd = self.v_target
                self.yaw += self.yaw_rate * dt
            # the lag's exact solution over dt: a thread starved under load takes one long
            # step that lands where many short ones would have
            decay = math.exp(-dt / VELOCITY_LAG_S)
            self.p += v_cmd * dt + (self.v - v_cmd) * (VELOCITY_LAG_S * (1.0 - decay))
            self.v = v_cmd + (self.v - v_cmd) * decay

    # -- incoming

    def _ack(self, command: int, result: int) -> None:
        self._send(self._conn.mav.command_ack_encode(command, result))

    def _text(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        self._send(self._conn.mav.statustext_encode(severity, text.encode()))

    def _handle(self, msg: mav.MAVLink_message) -> None:
        kind = msg.get_type()
        m = self._conn.mav
        if kind == "PARAM_REQUEST_LIST":
            self.rx.param_list_requests += 1
            self._text("ArduCopter V4.7.0-dev (90700977)")
            for i, (name, value) in enumerate(self.params.items()):
                if self.list_limit is not None and i >= self.list_limit:
                    break
                self._send(m.param_value_encode(name.encode(), value,
                                                mav.MAV_PARAM_TYPE_REAL32, len(self.params), i))
        elif kind == "PARAM_REQUEST_READ":
            names = list(self.params)
            if 0 <= msg.param_index < len(names):
                name = names[msg.param_index]
                self._send(m.param_value_encode(name.encode(), self.params[name],
                                                mav.MAV_PARAM_TYPE_REAL32, len(names),
                                                msg.param_index))
        elif kind == "REQUEST_DATA_STREAM":
            self.rx.stream_requests += 1
            self.rx.stream_stops += msg.start_stop == 0
        elif kind == "COMMAND_LONG":
            self._command(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            t = self.t_ap()
            with self.lock:
                self.rx.setpoints.append((t, msg.coordinate_frame, msg.type_mask,
                                          (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz,
                                           msg.yaw, msg.yaw_rate)))
                if self.mode != GUIDED or not self.armed:
                    return
                if msg.type_mask == 1479:
                    if self.die_on_velocity:
                        os.kill(os.getpid(), signal.SIGKILL)
                    self.p_target = None
                    self.yaw_target = None
                    self.v_target = np.array([msg.vx, msg.vy, msg.vz])
                    self.yaw_rate = msg.yaw_rate
                    self.last_velocity_sp_ap = t
                elif msg.type_mask == 2552:
                    self.p_target = np.array([msg.x, msg.y, msg.z])
                    self.yaw_target = msg.yaw

    def _command(self, msg: mav.MAVLink_command_long_message) -> None:
        cmd = int(msg.command)
        self.rx.commands.append(cmd)
        m = self._conn.mav
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            if self.die_on_interval:
                os.kill(os.getpid(), signal.SIGKILL)
            msg_id, interval_us = int(msg.param1), msg.param2
            self.rx.intervals[msg_id] = interval_us
            name = {mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
                    mav.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE"}.get(msg_id)
            if name is not None and interval_us > 0:
                self.intervals_s[name] = interval_us * 1e-6
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(msg.param1)
            if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                sw = (4 << 24) | (7 << 16) | (0 << 8) | 0
                self._send(m.autopilot_version_encode(0, sw, 0, 0, 0, list(b"90700977"),
                                                      [0] * 8, [0] * 8, 0, 0, 0))
            elif msg_id == mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN and self._armable():
                lat, lon, alt = self.origin
                self._send(m.gps_global_origin_encode(int(lat * 1e7), int(lon * 1e7),
                                                      int(alt * 1000)))
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            if self.refuse_mode:
                self._ack(cmd, mav.MAV_RESULT_DENIED)
                return
            with self.lock:
                self.mode = int(msg.param2)
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
            self._next["HEARTBEAT"] = 0.0
        elif cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1 and (self.refuse_arm or not self._armable()):
                self._text("PreArm: fake refuses to arm", mav.MAV_SEVERITY_CRITICAL)
                self._ack(cmd, mav.MAV_RESULT_FAILED)
                return
            with self.lock:
                self.armed = msg.param1 == 1
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
            self._next["HEARTBEAT"] = 0.0
        elif cmd == mav.MAV_CMD_NAV_TAKEOFF:
            if not self.armed or self.mode != GUIDED:
                self._ack(cmd, mav.MAV_RESULT_FAILED)
                return
            with self.lock:
                self.takeoff_alt = float(msg.param7)
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED)
        else:
            self._ack(cmd, mav.MAV_RESULT_UNSUPPORTED)
