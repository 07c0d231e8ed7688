"""The lockstep physics server: the JSBSim X6 ownship stepped once per ArduPilot SITL frame.

SITL started with ``--model JSON:127.0.0.1`` sends one servo packet per frame to UDP
127.0.0.1:9002 + 10 * instance and waits for the physics' reply before its clock moves on
(:mod:`sitl.lockstep.json_protocol`). :class:`LockstepPhysics` answers each frame: motor
PWMs 1..6 -> u = (PWM - 1000) / 1000 -> :meth:`aircraft.multirotor.X6Ownship.step_motors`
(JSBSim's rotor model: first-order spin-up, thrust and yaw torque per motor; the card's wind
in JSBSim's atmosphere) -> IMU (gyro, specific force), position, velocity, attitude.

Physics rate: 800 Hz (1250 us per frame), chosen for exactness. SITL samples its simulated
IMU once per physics frame and ArduCopter refuses to arm below 1.8 x its loop rate
(SCHED_LOOP_RATE 400 Hz: "PreArm: Gyro 0 rate 400Hz < loop ratex1.8 720Hz"), so a 400 Hz
physics, one frame per loop, cannot fly. 800 Hz is the lowest rate above 720 Hz that keeps
both clocks exact: SITL's integer-microsecond clock advances by exactly 1250 us per frame
(:func:`json_protocol.next_timestamp`), in step with the physics, and every 400 Hz loop
iteration spans exactly two frames. The 600 Hz tick cannot be hit exactly by any rate SITL
can keep: a rate common to 400 and 600 Hz is a multiple of 1200 Hz, whose 833.3 us frame is
no whole number of microseconds (SITL would truncate it to 833 us: its clock would drift
0.04 % from the physics, and a 2500 us loop would sometimes span four frames). At 800 Hz every
3rd tick (200 Hz, 5 ms = 4 frames) falls on a frame; advancing to any other tick steps to the
first frame at or after it, so the ownship leads the tick by 0, 0.42 or 0.83 ms (less than
one frame) and is never behind. SIM_RATE_HZ is set to the same 800 (x6-lockstep.parm).

Ground: the X6 model has no contact points. Until the rotors' thrust exceeds the weight, the
vehicle rests level at home (zero velocity, specific force (0, 0, -g)) while a Python copy of
the rotor lag (same tau and thrust curve) follows the motor commands; at lift-off the JSBSim
X6 is placed there, trimmed (rotors at the hover thrust), and flown by the motors. Sinking
below the ground while descending puts it back on the ground.

Frame counts: a repeated count (SITL re-sends after 1 s of wall time without a reply, e.g.
while a slow perception step holds the loop) is not answered again; a jump counts lost
frames; a count that goes backwards is a SITL restart: the vehicle goes back to home on the
ground and the physics clock to 0.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import logging
import math
import os
import select
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aircraft.geodesy import Site
from aircraft.multirotor import X6Ownship
from aircraft.multirotor_control import G_MSS, thrust_fraction
from aircraft.wind import Wind
from sitl.lockstep.errors import LockstepError
from sitl.lockstep.json_protocol import (
    MAGIC_16,
    SERVO_16_SIZE,
    FrameKind,
    FrameTracker,
    LockstepProtocolError,
    PhysicsSample,
    format_reply,
    next_timestamp,
    parse_servo_packet,
    unpack_servo_16,
)

_LOG = logging.getLogger(__name__)

PHYSICS_RATE_HZ = 800
"""Lockstep physics rate, Hz: two frames per 400 Hz ArduCopter loop (see the module docstring)."""
BASE_JSON_PORT = 9002
"""SITL's JSON physics port for instance 0; instance I uses 9002 + 10 * I."""
_CLONE_NEWNET = 0x40000000
_SIOCGIFFLAGS = 0x8913
_SIOCSIFFLAGS = 0x8914
_IFF_UP = 0x1


def json_port(instance: int) -> int:
    """UDP port SITL instance ``instance`` sends its servo packets to."""
    return BASE_JSON_PORT + 10 * int(instance)


def _loopback_up() -> None:
    """Bring ``lo`` up in this thread's network namespace (``unshare --net`` leaves it down)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        ifreq = struct.pack("16sH14s", b"lo", 0, b"")
        flags = struct.unpack("16sH14s", fcntl.ioctl(s, _SIOCGIFFLAGS, ifreq))[1]
        if not flags & _IFF_UP:
            fcntl.ioctl(s, _SIOCSIFFLAGS, struct.pack("16sH14s", b"lo", flags | _IFF_UP, b""))


def open_physics_socket(port: int, netns_pid: int | None = None) -> socket.socket:
    """A UDP socket bound to 127.0.0.1:port, in the network namespace of netns_pid if given.

    The socket is created by a short-lived thread that joins the other process's network
    namespace (``setns``, Linux, needs the rights ``unshare --net`` needed) and brings that
    namespace's loopback interface up (a fresh namespace has it down); the socket stays in
    that namespace, so SITL isolated there reaches it on its own loopback and nothing outside
    does.

    Raises:
        LockstepError: setns or bind failed.
    """
    result: dict[str, object] = {}
    if netns_pid is not None:
        # the pid is `unshare`'s until it execs SITL: wait until its namespace is a new one
        own = os.readlink("/proc/self/ns/net")
        deadline = time.monotonic() + 10.0
        while True:
            try:
                theirs = os.readlink(f"/proc/{netns_pid}/ns/net")
            except OSError as err:
                raise LockstepError(f"process {netns_pid} is gone: {err}") from err
            if theirs != own:
                break
            if time.monotonic() > deadline:
                raise LockstepError(f"process {netns_pid} did not enter its own network namespace")
            time.sleep(0.002)

    def make() -> None:
        try:
            if netns_pid is not None:
                libc = ctypes.CDLL("libc.so.6", use_errno=True)
                fd = os.open(f"/proc/{netns_pid}/ns/net", os.O_RDONLY)
                try:
                    if libc.setns(fd, _CLONE_NEWNET) != 0:
                        err = ctypes.get_errno()
                        raise OSError(err, os.strerror(err))
                finally:
                    os.close(fd)
                _loopback_up()
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", port))
            result["sock"] = sock
        except OSError as err:
            result["error"] = err

    thread = threading.Thread(target=make, name="lockstep-socket")
    thread.start()
    thread.join()
    if "error" in result:
        where = f"the network namespace of pid {netns_pid}" if netns_pid else "this namespace"
        raise LockstepError(f"cannot bind UDP 127.0.0.1:{port} in {where}: {result['error']}")
    sock = result["sock"]
    assert isinstance(sock, socket.socket)
    return sock


@dataclass(frozen=True)
class PhysicsStats:
    """Counters of the lockstep link.

    Attributes:
        frames: frames stepped and answered.
        repeated: repeated frame counts (not answered again).
        lost: frames missing from the count sequence.
        restarts: SITL restarts seen.
        bad_packets: datagrams that were no servo packet.
        liftoffs: ground -> air transitions.
        touchdowns: air -> ground transitions.
    """

    frames: int
    repeated: int
    lost: int
    restarts: int
    bad_packets: int
    liftoffs: int
    touchdowns: int


class LockstepPhysics:
    """The X6 ownship as SITL's JSON physics (one instance per SITL).

    Args:
        site: the card's site (origin of the site NED frame).
        wind: the card's wind (JSBSim atmosphere; ignored while on the ground).
        home_ned: (3,) SITL's home in the site frame, m (on the ground: home_ned[2] = 0).
        home_yaw_rad: heading on the ground, rad.
        rate_hz: physics rate (must divide 1e6 us: a whole number of microseconds per frame).
        turbulence_seed: JSBSim turbulence seed.
    """

    def __init__(self, site: Site, wind: Wind, home_ned: np.ndarray, home_yaw_rad: float,
                 rate_hz: int = PHYSICS_RATE_HZ, turbulence_seed: int = 0) -> None:
        if rate_hz <= 0 or 1_000_000 % rate_hz != 0:
            raise LockstepError(f"rate_hz {rate_hz}: must divide 1e6 (whole microseconds)")
        self.rate_hz = int(rate_hz)
        self.step_us = 1_000_000 // self.rate_hz
        self.dt_s = 1.0 / self.rate_hz
        self.home_ned = np.asarray(home_ned, dtype=float).reshape(3).copy()
        self.home_yaw_rad = float(home_yaw_rad)
        self.x6 = X6Ownship(site, wind, self.dt_s, turbulence_seed)
        rp = self.x6.ROTORS
        self._t_max = rp.thrust_max_n
        self._expo = rp.thrust_expo
        self._lag = 1.0 - math.exp(-self.dt_s / rp.tau_s)
        self._weight_n = self.x6.mass_kg * G_MSS
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self._free_run: threading.Thread | None = None
        self._free_stop = threading.Event()
        self._free_error: BaseException | None = None
        self.free_run_cap: int | None = None
        """The frame the free run holds SITL at (None: no cap)."""
        self.tracker = FrameTracker()
        self.bad_packets = 0
        self.liftoffs = 0
        self.touchdowns = 0
        self.frame_rate_hz: int | None = None
        """SITL's latest frame_rate field, Hz."""
        self.pwm_us: tuple[int, ...] = ()
        """The latest servo outputs, us."""
        self._airborne_state: tuple[float, ...] | None = None
        self.before_reply: Callable[[], None] | None = None
        """Called once in the serving thread after the next frame was stepped and before its
        reply is sent, then cleared: SITL is blocked on that reply (it reads nothing until it
        has it), so what the call hands SITL is read when this frame is answered, in every
        run. The lockstep ownship's MAVLink deliveries (:mod:`sitl.lockstep.ownship`)."""
        self.frame_timing = False
        """Measure serve_one's thread CPU time (benchmarks): three clock reads per datagram,
        ~1 us, into recv_cpu_ns, frame_cpu_ns and send_cpu_ns."""
        self.recv_cpu_ns = 0
        """Thread CPU in the receive system call while frame_timing, ns (kernel work and the
        context switches of a blocking receive; the wait itself costs no CPU)."""
        self.frame_cpu_ns = 0
        """Thread CPU in handle_datagram while frame_timing, ns (the physics frame)."""
        self.send_cpu_ns = 0
        """Thread CPU in the reply's send system call while frame_timing, ns."""
        self._reset_vehicle()

    # ------------------------------------------------------------------ state
    def _reset_vehicle(self) -> None:
        """Home, on the ground, motors stopped, physics clock 0."""
        self.frames = 0
        self._ts = 0.0
        self.grounded = True
        self._thrust_frac = [0.0] * 6  # rotor (omega / omega_max)^2 on the ground
        self._rest_ned = self.home_ned.copy()
        self._rest_ned[2] = 0.0
        self._rest_yaw = self.home_yaw_rad
        self._airborne_state = None

    @property
    def time_s(self) -> float:
        """Physics time, s: frames * dt (SITL's clock moves by exactly dt per frame)."""
        return self.frames * self.step_us * 1e-6

    def truth(self) -> tuple[float, ...]:
        """The truth state as 12 floats: p_ned (site) m, v_ned m/s, roll/pitch/yaw rad, p/q/r."""
        if self.grounded:
            r = self._rest_ned
            return (float(r[0]), float(r[1]), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self._rest_yaw,
                    0.0, 0.0, 0.0)
        return self.x6.read_state_floats()

    def stats(self) -> PhysicsStats:
        """Return the link counters."""
        t = self.tracker
        return PhysicsStats(self.frames, t.repeated, t.lost, t.restarts, self.bad_packets,
                            self.liftoffs, self.touchdowns)

    # ------------------------------------------------------------------ one frame
    def _step(self, u: list[float]) -> None:
        if self.grounded:
            lag = self._lag
            total = 0.0
            for i in range(6):
                target = thrust_fraction(u[i], self._expo)
                # omega lags first-order; thrust ~ omega^2
                w = math.sqrt(self._thrust_frac[i])
                w += (math.sqrt(target) - w) * lag
                self._thrust_frac[i] = w * w
                total += w * w
            if total * self._t_max > self._weight_n:
                self.x6.reset(self._rest_ned.copy(), np.zeros(3), self._rest_yaw)
                self.grounded = False
                self.liftoffs += 1
                self.x6.step_motors(u)
                self._airborne_state = self.x6.read_state_floats()
        else:
            self.x6.step_motors(u)
            s = self._airborne_state = self.x6.read_state_floats()
            if s[2] > 0.0 and s[5] > 0.0:
                self.grounded = True
                self.touchdowns += 1
                self._thrust_frac = [
                    (w / self.x6.ROTORS.omega_max_rad_s) ** 2
                    for w in self.x6.rotor_speeds_rad_s()
                ]
                self._rest_ned = np.array([s[0], s[1], 0.0])
                self._rest_yaw = s[8]
        self.frames += 1

    def _reply_values(self) -> tuple[float, ...]:
        """The reply's 16 floats in :data:`json_protocol.REPLY_ORDER` (the per-frame fast path)."""
        h = self.home_ned
        if self.grounded:
            r = self._rest_ned
            return (self._ts, 0.0, 0.0, 0.0, 0.0, 0.0, -G_MSS, float(r[0] - h[0]),
                    float(r[1] - h[1]), float(-h[2]), 0.0, 0.0, self._rest_yaw, 0.0, 0.0, 0.0)
        s = self._airborne_state
        if s is None:
            s = self.x6.read_state_floats()
        fx, fy, fz = self.x6.specific_force_floats()
        return (self._ts, s[9], s[10], s[11], fx, fy, fz, s[0] - float(h[0]), s[1] - float(h[1]),
                s[2] - float(h[2]), s[6], s[7], s[8], s[3], s[4], s[5])

    def sample(self) -> PhysicsSample:
        """What the last reply said (timestamp, IMU, position from home, velocity, attitude)."""
        v = self._reply_values()
        return PhysicsSample(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8], v[9]),
                             (v[13], v[14], v[15]), (v[10], v[11], v[12]))

    def handle_datagram(self, data: bytes) -> bytes | None:
        """Process one datagram from SITL; return the reply to send (None: send nothing).

        The common frame (a 16-channel packet, the next count) takes a fast path: one
        precompiled unpack, the motor commands computed inline as
        :meth:`json_protocol.ServoFrame.motor_commands` does (same expression, same floats),
        the state read once per frame and the reply formatted from a bytes template. Every
        other datagram takes the general path below; both give the same bytes.
        """
        if len(data) == SERVO_16_SIZE:
            fields = unpack_servo_16(data)
            last = self.tracker.last_count
            if fields[0] == MAGIC_16 and last is not None and fields[2] == last + 1:
                self.tracker.last_count = fields[2]
                self.frame_rate_hz = fields[1]
                self.pwm_us = pwm = fields[3:]
                u = [(w - 1000.0) / 1000.0 for w in pwm[:6]]
                self._step([0.0 if c < 0.0 else (1.0 if c > 1.0 else c) for c in u])
                self._ts = next_timestamp(self._ts, self.step_us)
                return format_reply(self._reply_values())
        try:
            frame = parse_servo_packet(data)
        except LockstepProtocolError as err:
            self.bad_packets += 1
            if self.bad_packets <= 3:
                _LOG.warning("lockstep: %s", err)
            return None
        kind = self.tracker.classify(frame.frame_count)
        if kind is FrameKind.REPEATED:
            return None
        if kind is FrameKind.RESTART:
            _LOG.warning("lockstep: SITL restarted (frame %d after %s): vehicle back home",
                         frame.frame_count, self.tracker.last_count)
            self._reset_vehicle()
        elif kind is FrameKind.LOST and self.tracker.lost:
            _LOG.warning("lockstep: %d frame(s) lost before frame %d", self.tracker.lost,
                         frame.frame_count)
        self.frame_rate_hz = frame.frame_rate_hz
        self.pwm_us = frame.pwm_us
        self._step(frame.motor_commands())
        self._ts = next_timestamp(self._ts, self.step_us)
        return format_reply(self._reply_values())

    # ------------------------------------------------------------------ the socket
    RECV_TIMEOUT_S = 0.1
    """Kernel receive timeout of the physics socket (SO_RCVTIMEO), s: one wait of serve_one."""

    def attach(self, sock: socket.socket) -> None:
        """Serve on sock (from :func:`open_physics_socket`).

        The socket is put in blocking mode with a kernel receive timeout: one system call per
        receive and per send (a Python socket timeout would add a poll() before each).
        """
        sock.settimeout(None)
        sec = int(self.RECV_TIMEOUT_S)
        usec = int(round((self.RECV_TIMEOUT_S - sec) * 1e6))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("ll", sec, usec))
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock = sock

    def serve_one(self) -> bool:
        """Receive one datagram (waiting at most RECV_TIMEOUT_S) and answer it.

        Returns:
            True when a frame was stepped, False on a timeout or an ignored datagram.
        """
        sock = self._sock
        if sock is None:
            raise LockstepError("no socket attached")
        if self.frame_timing:
            return self._serve_one_timed(sock)
        try:
            data, addr = sock.recvfrom(512)
        except (BlockingIOError, TimeoutError):
            return False
        except OSError as err:
            raise LockstepError(f"lockstep socket failed: {err}") from err
        before = self.frames
        reply = self.handle_datagram(data)
        if reply is not None:
            hook = self.before_reply
            if hook is not None and self.frames != before:
                self.before_reply = None
                hook()
            sock.sendto(reply, addr)
        return self.frames != before

    def _serve_one_timed(self, sock: socket.socket) -> bool:
        """serve_one with its thread CPU time split into receive, frame and send."""
        t0 = time.thread_time_ns()
        try:
            data, addr = sock.recvfrom(512)
        except (BlockingIOError, TimeoutError):
            self.recv_cpu_ns += time.thread_time_ns() - t0
            return False
        except OSError as err:
            raise LockstepError(f"lockstep socket failed: {err}") from err
        t1 = time.thread_time_ns()
        before = self.frames
        reply = self.handle_datagram(data)
        t2 = t3 = time.thread_time_ns()
        if reply is not None:
            hook = self.before_reply
            if hook is not None and self.frames != before:
                self.before_reply = None
                hook()  # its CPU is its owner's to count
                t3 = time.thread_time_ns()
            sock.sendto(reply, addr)
        t4 = time.thread_time_ns()
        self.recv_cpu_ns += t1 - t0
        self.frame_cpu_ns += t2 - t1
        self.send_cpu_ns += t4 - t3
        return self.frames != before

    def wait_sitl_waiting(self, timeout_s: float = 2.0) -> bool:
        """Wait until SITL's next servo packet is queued: SITL is then blocked on the physics.

        From then until the next frame is answered SITL reads nothing (its serial ports are
        polled in the main loop, between frames), so bytes put on its serial port now are read
        at the start of the next frame in every run. A queued re-send of the frame already
        answered (SITL re-sends after 1 s of wall time without a reply: a slow loop) does not
        count: SITL may still be running its loop after that reply, reading its serial ports,
        so the re-send is consumed (counted as repeated) and the wait goes on for the next
        frame. Returns False on a timeout.
        """
        sock = self._sock
        if sock is None:
            return False
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0:
                return False
            ready, _, _ = select.select([sock], [], [], left)
            if not ready:
                return False
            try:
                data = sock.recv(512, socket.MSG_PEEK)
            except (BlockingIOError, TimeoutError, InterruptedError):
                continue
            except OSError:
                return False
            try:
                count = parse_servo_packet(data).frame_count
            except LockstepProtocolError:
                return True  # serve_one counts and drops it
            if self.tracker.last_count is None or count != self.tracker.last_count:
                return True
            with contextlib.suppress(BlockingIOError, TimeoutError, InterruptedError):
                sock.recv(512)  # the re-send of a frame already answered
                self.tracker.repeated += 1

    def run_until(self, t_s: float, wall_timeout_s: float = 10.0,
                  alive: Callable[[], str | None] | None = None) -> None:
        """Step frames until the physics time reaches t_s (the first frame at or after it).

        See :meth:`run_to_frame` for the arguments and errors.
        """
        self.run_to_frame(math.ceil(t_s * self.rate_hz - 1e-6), wall_timeout_s, alive)

    def run_to_frame(self, frame: int, wall_timeout_s: float = 10.0,
                     alive: Callable[[], str | None] | None = None) -> None:
        """Step frames (in this thread) until ``frames`` reaches frame.

        Args:
            frame: target frame number (physics time frame / rate_hz).
            wall_timeout_s: longest wall time without any frame before LockstepError.
            alive: returns a message when SITL has died (else None), checked while waiting.

        Raises:
            LockstepError: no frame for wall_timeout_s, or ``alive`` reports SITL gone.
        """
        with self._lock:
            last = time.monotonic()
            while self.frames < frame:
                if self.serve_one():
                    last = time.monotonic()
                    continue
                why = alive() if alive is not None else None
                if why:
                    raise LockstepError(why)
                if time.monotonic() - last > wall_timeout_s:
                    raise LockstepError(
                        f"no SITL frame for {wall_timeout_s:g} s (wall) at physics time "
                        f"{self.time_s:.3f} s")

    # ------------------------------------------------------------------ free running
    def start_free_run(self, cap_frame: int | None = None, extend_frames: int = 0,
                       hold_wall_s: float = 0.5) -> None:
        """Answer every frame at once in a background thread (SITL then runs flat out).

        Args:
            cap_frame: hold SITL once ``frames`` reaches this frame (None: no cap), so that
                however fast SITL runs while the caller's wall-clock waits go on, the free run
                ends at a frame that does not depend on them.
            extend_frames: when SITL has been held at the cap for hold_wall_s of wall time and
                the free run goes on (the caller still needs SITL's answers), the cap moves on
                by this many frames (logged; 0: SITL stays held).
            hold_wall_s: see extend_frames, s.
        """
        if self._free_run is not None:
            return
        self._free_stop.clear()
        self._free_error = None
        self.free_run_cap = cap_frame

        def loop() -> None:
            try:
                with self._lock:
                    while not self._free_stop.is_set():
                        cap = self.free_run_cap
                        if cap is not None and self.frames >= cap:
                            if self._free_stop.wait(hold_wall_s) or extend_frames <= 0:
                                continue
                            self.free_run_cap = cap + extend_frames
                            _LOG.warning("lockstep: free run held at %.0f s for %g s (wall) and "
                                         "still needed: on to %.0f s", cap / self.rate_hz,
                                         hold_wall_s, self.free_run_cap / self.rate_hz)
                            continue
                        self.serve_one()
            except BaseException as err:  # reported by stop_free_run / check_free_run
                self._free_error = err

        self._free_run = threading.Thread(target=loop, name="lockstep-free-run", daemon=True)
        self._free_run.start()

    def check_free_run(self) -> None:
        """Raise what stopped the free-running thread, if anything did."""
        if self._free_error is not None:
            raise LockstepError(f"free-running physics failed: {self._free_error}")

    def stop_free_run(self) -> None:
        """Stop the background thread (the caller then steps with :meth:`run_until`)."""
        thread, self._free_run = self._free_run, None
        if thread is None:
            return
        self._free_stop.set()
        thread.join(timeout=5.0)
        self.check_free_run()

    def close(self) -> None:
        """Stop serving and close the socket."""
        self._free_stop.set()
        if self._free_run is not None:
            self._free_run.join(timeout=5.0)
            self._free_run = None
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
