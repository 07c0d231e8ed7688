"""Lockstep SITL ownship: real ArduCopter flies the JSBSim X6 on the encounter's one clock.

ArduCopter SITL runs with ``--model JSON:127.0.0.1`` (:mod:`sitl.lockstep.process`, isolated
like :mod:`sitl.ardupilot.process`: private network namespace, MAVLink through a pty relay) and
:class:`sitl.lockstep.physics.LockstepPhysics` is its physics: SITL's clock moves only when the
physics answers a frame. The DroneKit adapter of :mod:`sitl.ardupilot.adapter` flies it.

``reset(p_ned, v_ned, yaw, tick)``:

1. (first reset only) SITL starts with home on the ground below the run-up point
   ``p_ned - v_ned * runup_s``; the physics answers every frame at once in a background thread
   (SITL flat out) while the adapter connects and waits until armable (parameters, streams:
   nothing that changes the flight; this part follows wall-clock timing);
2. from physics time SETUP_START_S (90 s) on everything is lockstep, in the caller's thread, at
   fixed frames: GUIDED, arm (retried each second while refused), take-off to ``-p_ned[2]``
   (done when the truth reaches 95 %), a position target at the run-up point with heading
   ``yaw`` (re-sent each second; done when the truth is within 1 m, 0.5 m/s and 5 deg), a hold
   of ``settle_s``, then the setpoint ``v_ned`` every 20 ms of physics time until the truth
   crosses the plane through ``p_ned`` normal to ``v_ned``; that frame is the encounter's
   ``tick``.

``advance_to(tick)`` steps frames until the physics time reaches ``t0 + (tick - tick0) / 600``
(the first 800 Hz frame at or after it: see :mod:`sitl.lockstep.physics` for the rate
choice), so the intruder, perception and CBF of the encounter loop and ArduCopter share one
clock; a slow perception step holds SITL instead of being outrun. ``send_setpoint`` encodes the
SET_POSITION_TARGET_LOCAL_NED; the physics writes it into SITL's pty once it has stepped the
next frame, before answering it, and waits until it is in SITL's serial input, so the
autopilot reads it at a reproducible autopilot time (in "loopback" isolation: sent through
DroneKit once SITL waits for the next frame, then awaited the same way).

Speed (bench_lockstep): in lockstep SITL's main thread and the loop thread share one CPU
while frames are stepped (``one_cpu``), ArduCopter's classic telemetry streams are stopped
(``classic_streams``) and the deliveries above take no thread of DroneKit's or the relay's.

``odometry()`` is the physics' truth (the JSBSim X6 ArduCopter flies), with
``time_s = tick0 / 600 + (t_physics - t0)``: deterministic, unlike MAVLink telemetry whose
arrival depends on wall-clock scheduling. ArduCopter's own estimate stays available through
``adapter.sample()``.

Repeatability (same binary, card and seed: the same run, bit for bit): SITL's sensor noise,
dataflash log and the saving of the learnt hover throttle are off (x6-lockstep.parm);
everything that changes the flight happens at fixed frames; a MAVLink message is handed to SITL
only while SITL waits for a frame, so SITL reads it at the next frame in every run; and nothing
else reaches SITL once the link is up (no DroneKit heartbeats or parameter requests, no
setpoint re-sends from DroneKit's thread). What used to depend on the wall clock:

* SITL at ``--speedup`` 1000: its ``wait_clock`` then reads SERIAL0 early whenever more than
  1 KiB of its output waits in the pty (the relay a little behind), so a setpoint was parsed a
  400 Hz loop earlier in some runs (the first run of a process, mostly: E1 nominal 0.8-5 mm
  apart). Now ``--speedup 1`` with ``no_time_sync`` in the physics' replies;
* the free run went on, flat out, while the adapter's wall-clock waits ran, and a boot that
  ended past 89 s started the set-up at 120 s instead of 90 s; now the free run holds SITL at
  SETUP_START_S;
* a set-up command's ack not seen within 2 s (wall) stepped an extra frame; a message not in
  SITL's input within 0.5 s was left to a later frame: now 10 s and 5 s, and counted
  (``link_stats``: ``lockstep_ack_extra_frames``, ``lockstep_late_deliveries``);
* a link silent for 3 s of wall time (SITL held by a slow perception step) was a lost link.

Measured (this machine, 05:20-05:30 UTC, ArduCopter V4.7.0-dev of July 2025): E1 nominal 4
runs in one process and E4 ViSafe 5 runs: identical logs and result.json (E4 72.865 m every
time); before, E1 nominal 3 runs: 1.5 and 5.6 mm apart (one set-up at 120 s).

Found and removed (17 Dec): the first lockstep run of a Python process sometimes differed from
the later ones by 0.5-3 mm (E1 nominal; physics replies and delivery frames identical up to a
1 us PWM difference). DroneKit's parameter watchdog was still on in that run: the adapter
replaced ``master.mav.param_request_read_send``, but pymavlink replaces ``master.mav`` with a
new MAVLink object when the first MAVLink 2 packet arrives, which happens only in the first
connection of a process (the switch sets MAVLINK20 for the later ones). Whenever the boot's
parameter download ended incomplete, the watchdog then asked for 51 missing parameters every
second of wall time all through the lockstep run (measured: 958 PARAM_REQUEST_READ sent after
the free run in one first run, 0 in the later runs; in a run that differed, SITL answered
PARAM_VALUE until the run's last frame), reaching SITL at wall-clock frames, and a burst of them
could end ``_deliver``'s TIOCINQ wait before the setpoint itself was in SITL's input. Now
:func:`sitl.ardupilot.adapter.disable_param_watchdog` removes the watchdog from DroneKit's loop
(checked again after the first heartbeat); before the free run ends the link is drained
(``_quiesce_link``: nothing left in DroneKit's queue, the relay or the pty); and ``_deliver``
waits for every byte the relay wrote, counting bytes beyond the message (``stray_bytes``,
``lockstep_stray_bytes`` in link_stats: 0 in a repeatable run).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import math
import os
import select
import struct
import termios
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aircraft.geodesy import Site
from aircraft.wind import CALM, Wind
from sitl.ardupilot.adapter import AdapterTimeouts, DroneKitAdapter
from sitl.ardupilot.ownship import SitlOwnshipBase
from sitl.ardupilot.process import (
    SitlConfig,
    SitlHome,
    SitlProcessError,
    find_default_params,
    resolve_binary,
)
from sitl.lockstep.physics import (
    PHYSICS_RATE_HZ,
    LockstepError,
    LockstepPhysics,
    json_port,
    open_physics_socket,
)
from sitl.lockstep.process import LockstepSitlProcess
from sitl.ownship import (
    TICK_HZ,
    OwnshipFault,
    OwnshipFaultKind,
    OwnshipOdometry,
    VelocitySetpoint,
)

_LOG = logging.getLogger(__name__)


def _tty_inq(fd: int) -> int:
    """Bytes waiting in a tty's input queue (TIOCINQ); -1 if the fd is unusable."""
    try:
        return struct.unpack("i", fcntl.ioctl(fd, termios.TIOCINQ, b"\0\0\0\0"))[0]
    except OSError:
        return -1


def _wait_in_serial_input(counters: Any, slave: int | None, relay: object | None,
                          queued_before: int, relayed_before: int, nbytes: int) -> bool:
    """Wait (DELIVER_WALL_S of wall time at most) until nbytes just sent are in SITL's serial input.

    With a relay: until its byte count has grown by nbytes with nothing of it still pending,
    and the pty slave's input queue (TIOCINQ) holds all it wrote since; without one, until
    that queue holds nbytes more. Bytes beyond nbytes that the relay wrote meanwhile are
    counted in ``counters.stray_bytes`` (the lockstep ownship's). True if they arrived in time.
    """
    deadline = time.monotonic() + DELIVER_WALL_S

    def arrived() -> bool:
        relayed = int(getattr(relay, "bytes_in", 0)) - relayed_before
        if relay is not None and (relayed < nbytes or getattr(relay, "_to_pty", b"")):
            return False
        want = relayed if relay is not None else nbytes
        return slave is None or _tty_inq(slave) >= queued_before + want

    if not arrived() and slave is not None and queued_before == 0:
        select.select([slave], [], [], DELIVER_WALL_S)  # readable: (some) bytes are in
    while not arrived() and time.monotonic() < deadline:
        time.sleep(0.00002)
    on_time = arrived()
    if relay is not None:
        extra = int(getattr(relay, "bytes_in", 0)) - relayed_before - nbytes
        if extra > 0:
            counters.stray_bytes += extra
            _LOG.warning("lockstep: %d byte(s) besides the message reached SITL during its "
                         "delivery: this run may not repeat another bit for bit", extra)
    return on_time


def _count_late_delivery(counters: Any) -> None:
    """Count (in ``counters.late_deliveries``) and say a message not in SITL within DELIVER_WALL_S."""
    counters.late_deliveries += 1
    _LOG.warning("lockstep: a message did not reach SITL within %g s (wall): this run may "
                 "not repeat another bit for bit", DELIVER_WALL_S)


class _PtyWriter:
    """pymavlink's writer (``MAVLink.file``) in lockstep: packets straight into SITL's pty.

    Each packet is written by the writing thread through the relay
    (:meth:`sitl.ardupilot.process._PtyRelay.write_direct`), in order with anything the relay
    still holds, and counted in the relay's ``bytes_in`` as before. While ``held`` (a
    delivery encoding its message), packets are kept in ``pending`` instead, for the
    delivery to write at its frame.
    """

    def __init__(self, relay: object) -> None:
        self.relay = relay
        self.held = False
        self.pending = bytearray()

    def write(self, buf: bytes | bytearray) -> None:
        if self.held:
            self.pending += buf
        else:
            self.relay.write_direct(bytes(buf))  # type: ignore[attr-defined]


class _FrameDelivery:
    """Bytes for SITL written by the physics after it stepped a frame, before answering it.

    Called once (:attr:`sitl.lockstep.physics.LockstepPhysics.before_reply`): writes the
    bytes into SITL's pty, then waits (DELIVER_WALL_S at most) until SITL's serial input
    holds them; counts a late delivery and bytes beyond them (other traffic written
    meanwhile) on the ownship, and its own thread CPU in the ownship's ``delivery_cpu_ns``.
    """

    def __init__(self, ownship: ArduPilotLockstepOwnship, relay: object, data: bytes) -> None:
        self.ownship = ownship
        self.relay = relay
        self.data = data

    def __call__(self) -> None:
        cpu0 = time.thread_time_ns()
        own, relay, data = self.ownship, self.relay, self.data
        slave = own._pty_slave()
        on_time = False
        try:
            queued_before = _tty_inq(slave) if slave is not None else 0
            relayed_before = int(getattr(relay, "bytes_in", 0))
            relay.write_direct(data)  # type: ignore[attr-defined]
            on_time = _wait_in_serial_input(own, slave, relay, queued_before, relayed_before,
                                            len(data))
        except (OSError, ValueError) as err:  # the pty is gone: SITL's end shows as a fault
            _LOG.warning("lockstep: delivery failed: %s", err)
        if not on_time:
            _count_late_delivery(own)
        own.delivery_cpu_ns += time.thread_time_ns() - cpu0


PROJECT_PARAMS = Path(__file__).resolve().with_name("x6-lockstep.parm")
"""The project's parameter file for the X6 (applied after ArduPilot's copter + hexa defaults)."""

MODE_NAME = "lockstep"
"""How the lockstep mode shows in the autopilot string of results."""


@dataclass(frozen=True)
class LockstepOwnshipConfig:
    """How to run the lockstep SITL ownship.

    Attributes:
        site: the card's site (origin of the site NED frame).
        wind: the card's wind, acting on the JSBSim X6.
        binary: SITL binary (None: ``$VISAFE_ARDUCOPTER``).
        params_dir: directory with copter.parm and copter-hexa.parm (None: the binary's tree).
        extra_param_files: more parameter files, after the defaults and PROJECT_PARAMS.
        instance: SITL instance (MAVLink and JSON ports + 10 * instance).
        isolation: "auto", "netns" or "loopback" (see :mod:`sitl.ardupilot.process`).
        stream_hz: LOCAL_POSITION_NED / ATTITUDE rate during the set-up, Hz (>= 24).
        encounter_stream_hz: the same rates once lockstep starts (odometry is the truth, so
            telemetry is only for monitoring, ``adapter.sample()``; a low rate saves CPU:
            2 Hz against 10 Hz measured 2.5 us less per frame in DroneKit's reader thread and
            the relay, and less waiting for the GIL in the loop thread), Hz; 0 leaves them.
        classic_streams: keep ArduCopter's classic streams (SYS_STATUS, GPS_RAW_INT, RC and
            servo channels, VFR_HUD, ... at the 4 Hz the adapter asked for) once lockstep
            starts. Off: they are stopped before (nothing in lockstep reads them: ~100 of the
            ~120 messages per second of autopilot time, each parsed by DroneKit's thread in
            this process while the physics waits for the GIL).
        runup_s: run-up time at the encounter speed before the start point, s.
        settle_s: lockstep hold at the run-up point before the run-up, s.
        turbulence_seed: JSBSim turbulence seed of the X6.
        timeouts: the adapter's wait limits (parameter download cut to 5 s of autopilot time:
            the lockstep needs none of them, and a partial download only logs a warning).
        frame_wall_timeout_s: wall time without a SITL frame before the run faults, s.
        sitl_speedup: SITL's ``--speedup``. 1: the physics sets the pace (its replies carry
            ``no_time_sync``, so SITL does not sleep to hold this speed). Above 1, SITL's
            ``wait_clock`` reads its MAVLink port early whenever more than 1 KiB of its output
            waits in the pty (``TIOCOUTQ``: the relay a little behind, a wall-clock matter), so
            a setpoint can be parsed one 400 Hz loop earlier in one run than in another
            (measured: E1 repeats 0.8-5 mm apart).
        scratch_root: parent of SITL's per-run scratch directory.
        one_cpu: while lockstep runs, SITL's main thread and the loop thread (the one calling
            reset) share one CPU, the less busy one over PIN_SAMPLE_S (Linux affinity):
            SITL's for the rest of its run, the loop thread's while it steps frames (between
            steps its own CPUs are back, so what it does and the threads it starts there, a
            rendered pipeline's detector thread, keep every CPU). The two take turns (each
            waits while the other computes), so one CPU loses no parallelism, and each
            hand-off is then a switch on that CPU instead of a wake-up across CPUs (measured
            on a 2-core VM: 1.3-1.9x the real-time factor, 30-45 % less CPU per frame in
            either process).
    """

    site: Site
    wind: Wind = CALM
    binary: Path | None = None
    params_dir: Path | None = None
    extra_param_files: tuple[Path, ...] = ()
    instance: int = 0
    isolation: str = "auto"
    stream_hz: float = 50.0
    encounter_stream_hz: float = 2.0
    classic_streams: bool = False
    runup_s: float = 10.0
    settle_s: float = 8.0
    turbulence_seed: int = 0
    timeouts: AdapterTimeouts = field(default_factory=lambda: AdapterTimeouts(params_ap_s=5.0))
    frame_wall_timeout_s: float = 10.0
    sitl_speedup: float = 1.0
    scratch_root: Path | None = None
    one_cpu: bool = True


PIN_SAMPLE_S = 0.05
"""Wall time over which the CPUs' busy time is sampled to choose the lockstep's CPU, s."""


def _cpu_busy_ticks() -> dict[int, int]:
    """Busy clock ticks (all but idle and iowait) per CPU since boot ({} if unreadable)."""
    out: dict[int, int] = {}
    try:
        lines = Path("/proc/stat").read_text().splitlines()
    except OSError:
        return out
    for line in lines:
        name, *fields = line.split()
        if name.startswith("cpu") and name[3:].isdigit():
            ticks = [int(x) for x in fields]
            out[int(name[3:])] = sum(ticks) - ticks[3] - (ticks[4] if len(ticks) > 4 else 0)
    return out


def _current_cpu() -> int | None:
    """The CPU the calling thread last ran on (None if unknown)."""
    try:
        return int(Path("/proc/thread-self/stat").read_text().rsplit(")", 1)[1].split()[36])
    except (OSError, ValueError, IndexError):
        return None


def choose_cpu(allowed: set[int], sample_s: float = PIN_SAMPLE_S) -> int:
    """The allowed CPU that was least busy over sample_s of wall time (ties: this thread's)."""
    before = _cpu_busy_ticks()
    time.sleep(sample_s)
    after = _cpu_busy_ticks()
    here = _current_cpu()

    def busy(cpu: int) -> tuple[int, int]:
        return (after.get(cpu, 0) - before.get(cpu, 0), 0 if cpu == here else 1)

    return min(sorted(allowed), key=busy)


SETPOINT_PERIOD_S = 0.02
"""Setpoint period of the lockstep run-up and hold (the encounter's control rate, 50 Hz), s."""
SETUP_START_S = 90.0
"""Physics time at which the lockstep part of the set-up (mode, arm, take-off) starts, s.

Booting to armable, the parameter download and the stream requests (free-running, about
45-60 s of autopilot time) must be done by then: the free run holds SITL at this time, however
fast it ran meanwhile, so the lockstep part starts at the same frame in every run. A boot that
still needs SITL after a 0.5 s hold moves the start on by SETUP_GRID_S (logged; such a run
repeats other runs that started there, not those that started at SETUP_START_S)."""
SETUP_GRID_S = 30.0
"""Grid of the set-up start after a slow boot, s."""
COMMAND_STEP_S = 0.5
"""Physics time stepped after each set-up command before its ack is read, s."""
ACK_WAIT_WALL_S = 10.0
"""Wall time a set-up command's ack may take to arrive (SITL held) before a frame is stepped, s.

The ack leaves SITL during the COMMAND_STEP_S frames; what remains is the relay and DroneKit,
whose delay is wall-clock. Stepping a frame when the ack is merely late (the earlier 2 s on a
loaded machine) shifts everything after it by a frame: a run that no longer repeats."""
QUIESCE_WALL_S = 10.0
"""Wall time the adapter's queued traffic may take to reach SITL before lockstep begins, s."""
QUIET_FOR_S = 0.05
"""Wall time the link must stay idle (nothing queued in DroneKit, the relay or the pty) to
count as quiet, s: covers a message between DroneKit's queue and the relay's socket."""
DELIVER_WALL_S = 5.0
"""Wall time a MAVLink message may take to reach SITL's serial input before the physics steps
on without it (counted in ``late_deliveries``: such a run may not repeat), s."""
CHECK_PERIOD_S = 0.1
"""Physics time between two checks of the truth during take-off and goto, s."""
ARM_ATTEMPTS = 30
"""Arm attempts, one per second of physics time, before ARM_REFUSED."""
COPTER_MODE_GUIDED = 4
COPTER_MODE_GUIDED_CMD = 176  # MAV_CMD_DO_SET_MODE
_CUSTOM_MODE_ENABLED = 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
_CMD_ARM = 400  # MAV_CMD_COMPONENT_ARM_DISARM
_CMD_TAKEOFF = 22  # MAV_CMD_NAV_TAKEOFF
_MAV_RESULT_ACCEPTED = 0


class ArduPilotLockstepOwnship(SitlOwnshipBase):
    """ArduCopter SITL flying the JSBSim X6 through the JSON backend; an ``Ownship``."""

    def __init__(self, config: LockstepOwnshipConfig) -> None:
        self.config = config
        self.binary = resolve_binary(config.binary)
        self.param_files = (find_default_params(self.binary, config.params_dir)
                            + (PROJECT_PARAMS,) + tuple(config.extra_param_files))
        self.process: LockstepSitlProcess | None = None
        self.adapter: DroneKitAdapter | None = None
        self.physics: LockstepPhysics | None = None
        self._t0: float | None = None
        self._frame0 = 0
        self._tick0 = 0
        self._closed = False
        self._version: str | None = None
        self.setup_wall_s = 0.0
        """Wall time of the free-running part of the set-up (boot to armable), s."""
        self._wall0 = 0.0
        self.ack_extra_frames = 0
        """Frames stepped while waiting for a set-up command's ack (0 in a repeatable run)."""
        self.setup_frames: list[int] = []
        """Frame counts at the set-up milestones (command sent, take-off, goto, run-up)."""
        self.setup_states: list[tuple[float, ...]] = []
        """The truth (12 floats, see LockstepPhysics.truth) at those milestones."""
        self.lockstep_start_s: float | None = None
        """Physics time the lockstep set-up started at, s."""
        self.boot_done_s: float | None = None
        """Physics time the free-running boot (link, armable, streams) was done at, s."""
        self._acks: list[tuple[int, int]] = []
        self._spt_len: int | None = None
        self.link_quiet = True
        """Whether the adapter's queued traffic had all reached SITL before lockstep began."""
        self.stray_bytes = 0
        """Bytes that reached SITL's serial port during a lockstep delivery besides the message
        delivered (0 in a repeatable run: other traffic arrives at wall-clock frames)."""
        self.late_deliveries = 0
        self.deliveries = 0
        """MAVLink messages delivered at a chosen frame (set-up commands, targets, setpoints)."""
        self.delivery_cpu_ns = 0
        """Thread CPU time of those deliveries, ns (waiting for SITL, encoding, writing)."""
        self._mav_file: tuple[object, object] | None = None
        self._pty_writer: _PtyWriter | None = None
        self._own_affinity: tuple[int, set[int]] | None = None
        self.lockstep_cpu: int | None = None
        """The CPU SITL and the loop thread share while lockstep runs (None: not pinned)."""
        """Messages that had not reached SITL's serial input within DELIVER_WALL_S (0 in a
        repeatable run)."""

    # -- protocol

    @property
    def autopilot_version(self) -> str:
        """Firmware string plus the mode: 'ArduCopter V4.7.0-dev (...) lockstep JSON 800 Hz'."""
        return f"{self._firmware()} {MODE_NAME} JSON {PHYSICS_RATE_HZ} Hz"

    def _start(self, p_home_ned: np.ndarray, yaw_rad: float, height_m: float) -> None:
        cfg = self.config
        home_ned = np.array([p_home_ned[0], p_home_ned[1], 0.0])
        lat, lon, _ = cfg.site.ned_to_geodetic(home_ned)
        home = SitlHome(lat, lon, cfg.site.alt_m, math.degrees(yaw_rad) % 360.0)
        physics = LockstepPhysics(cfg.site, cfg.wind, home_ned, yaw_rad,
                                  turbulence_seed=cfg.turbulence_seed)
        self.physics = physics
        process: LockstepSitlProcess | None = None

        def on_spawn(pid: int) -> None:
            assert process is not None
            netns_pid = pid if process.isolation == "netns" else None
            physics.attach(open_physics_socket(json_port(cfg.instance), netns_pid))
            # flat out, but never past SETUP_START_S (then on in SETUP_GRID_S steps, should
            # the link still need SITL): the lockstep part starts at a frame that does not
            # depend on how fast the free run went against the adapter's wall-clock waits
            physics.start_free_run(cap_frame=round(SETUP_START_S * physics.rate_hz),
                                   extend_frames=round(SETUP_GRID_S * physics.rate_hz))

        process = LockstepSitlProcess(SitlConfig(
            binary=self.binary, param_files=self.param_files, home=home,
            instance=cfg.instance, speedup=cfg.sitl_speedup, isolation=cfg.isolation,
            scratch_root=cfg.scratch_root), on_spawn)
        self.process = process
        process.start()
        exposed = process.exposed_sockets()
        if exposed:
            _LOG.warning("SITL sockets reachable beyond this machine: %s", exposed)
        # no setpoint re-sends from DroneKit's thread: they would reach SITL at wall-clock frames
        self.adapter = DroneKitAdapter(process.connection_string, cfg.site,
                                       stream_hz=cfg.stream_hz, timeouts=cfg.timeouts,
                                       process_check=self._process_check,
                                       resend_setpoints=False)
        self.adapter.connect()  # armable, parameters, streams: no effect on the flight
        # nothing reaches SITL from now on but what _deliver hands it at a chosen frame
        self.adapter.stop_gcs_heartbeats()
        self.adapter.resolve_origin()
        vehicle = self.adapter.vehicle
        assert vehicle is not None
        vehicle.add_message_listener("COMMAND_ACK", self._on_ack)
        self._set_encounter_streams()
        # everything the adapter queued while booting (by-index parameter requests above all:
        # a slow first run of a process leaves hundreds in DroneKit's queue) reaches SITL
        # now, while the free run still answers frames; none may trickle into the lockstep
        self.link_quiet = self._quiesce_link(QUIESCE_WALL_S)
        self._write_direct_to_pty()
        physics.stop_free_run()
        if cfg.one_cpu:
            self._share_one_cpu()
        self.boot_done_s = physics.time_s
        # lockstep from a fixed physics time on: mode, arm, take-off at fixed frames
        assert physics.free_run_cap is not None
        start = physics.free_run_cap / physics.rate_hz
        if start != SETUP_START_S:
            _LOG.warning("lockstep set-up starts at %.0f s, not %.0f s (slow boot): this run "
                         "will not repeat another bit for bit", start, SETUP_START_S)
        self.lockstep_start_s = start
        self._step_for(start - physics.time_s)
        self.setup_wall_s = time.monotonic() - self._wall0
        self._lockstep_command(COPTER_MODE_GUIDED_CMD, (_CUSTOM_MODE_ENABLED, COPTER_MODE_GUIDED),
                               "mode GUIDED", OwnshipFaultKind.MODE_REFUSED)
        for _ in range(ARM_ATTEMPTS):
            if self._lockstep_command(_CMD_ARM, (1,), "arm", OwnshipFaultKind.ARM_REFUSED,
                                      refused_ok=True) == _MAV_RESULT_ACCEPTED:
                break
            self._step_for(1.0)  # not armable yet: try again a second later (physics time)
        else:
            raise OwnshipFault(OwnshipFaultKind.ARM_REFUSED,
                               f"autopilot refused to arm {ARM_ATTEMPTS} times"
                               + self._recent_text())
        self._lockstep_command(_CMD_TAKEOFF, (0, 0, 0, 0, 0, 0, height_m), "takeoff",
                               OwnshipFaultKind.MODE_REFUSED)
        limit = physics.time_s + self.config.timeouts.takeoff_ap_s
        while -physics.truth()[2] < 0.95 * height_m:
            if physics.time_s > limit:
                raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                                   f"take-off to {height_m:g} m: not within "
                                   f"{self.config.timeouts.takeoff_ap_s:g} s" + self._recent_text())
            self._step_for(CHECK_PERIOD_S)

    def _share_one_cpu(self) -> None:
        """SITL's main thread and this thread on one CPU (see LockstepOwnshipConfig.one_cpu)."""
        pid = self.process.pid if self.process is not None else None
        if pid is None or not hasattr(os, "sched_setaffinity"):
            return
        tid = threading.get_native_id()
        try:
            own = os.sched_getaffinity(0)
            cpu = choose_cpu(own & os.sched_getaffinity(pid))
            os.sched_setaffinity(pid, {cpu})
        except (OSError, ValueError) as err:
            _LOG.warning("lockstep: SITL and the loop left on their CPUs: %s", err)
            return
        self._own_affinity = (tid, own)
        self.lockstep_cpu = cpu

    @contextlib.contextmanager
    def _on_lockstep_cpu(self) -> Iterator[None]:
        """The loop thread on the lockstep CPU for the frames stepped inside (see one_cpu)."""
        saved, cpu = self._own_affinity, self.lockstep_cpu
        if saved is None or cpu is None or saved[0] != threading.get_native_id():
            yield  # not pinned, or another thread steps: left where it is
            return
        try:
            os.sched_setaffinity(0, {cpu})  # this thread only (Linux: per thread)
        except OSError:
            yield
            return
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, saved[1])

    def _restore_affinity(self) -> None:
        """Forget the lockstep CPU (SITL ends with the run; the loop thread is not pinned)."""
        saved, self._own_affinity = self._own_affinity, None
        self.lockstep_cpu = None
        if saved is not None and saved[0] == threading.get_native_id():
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, saved[1])

    def _write_direct_to_pty(self) -> None:
        """From now on the adapter's packets go straight into SITL's pty (netns isolation).

        pymavlink's writer of the link (``MAVLink.file``: DroneKit's queue for its writer
        thread, or the UDP port) is replaced by :class:`_PtyWriter`, so a delivery is one
        system call in the sending thread instead of three thread hand-offs (DroneKit's
        writer thread, a loopback datagram, the relay's thread): the same bytes, in the same
        order, reaching SITL at the same frame. Restored before the link closes.
        """
        relay = self._relay()
        vehicle = self.adapter.vehicle if self.adapter is not None else None
        mav = getattr(getattr(getattr(vehicle, "_handler", None), "master", None), "mav", None)
        if relay is None or mav is None or not hasattr(relay, "write_direct"):
            return  # loopback isolation: DroneKit's own path
        self._mav_file = (mav, mav.file)
        self._pty_writer = mav.file = _PtyWriter(relay)

    def _milestone(self) -> None:
        assert self.physics is not None
        self.setup_frames.append(self.physics.frames)
        self.setup_states.append(self.physics.truth())

    def _recent_text(self) -> str:
        texts = self.adapter.statustexts()[-3:] if self.adapter is not None else []
        return f" (autopilot said: {' | '.join(texts)})" if texts else ""

    def _set_encounter_streams(self) -> None:
        """The lockstep telemetry (needs SITL running; sent in the free run, before lockstep).

        The classic streams stopped (unless ``classic_streams``), then LOCAL_POSITION_NED /
        ATTITUDE at encounter_stream_hz (or, if 0, at stream_hz again: stopping the streams
        reset them). The flight does not depend on what SITL sends: only this process's and
        SITL's CPU per frame does.
        """
        cfg = self.config
        if self.adapter is None or (cfg.encounter_stream_hz <= 0 and cfg.classic_streams):
            return
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        if not cfg.classic_streams:
            self.adapter.stop_data_streams()
        rate_hz = cfg.encounter_stream_hz if cfg.encounter_stream_hz > 0 else cfg.stream_hz
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
            self.adapter.set_message_interval(msg_id, rate_hz)

    def _on_ack(self, _vehicle: object, _name: str, msg: object) -> None:
        self._acks.append((int(msg.command), int(msg.result)))  # type: ignore[attr-defined]

    def _lockstep_command(self, command: int, params: tuple[float, ...], what: str,
                          kind: OwnshipFaultKind, refused_ok: bool = False) -> int:
        """COMMAND_LONG at this frame, COMMAND_STEP_S of physics, then its COMMAND_ACK result.

        The command reaches SITL at this frame and the physics then steps a fixed time, so the
        autopilot acts at the same autopilot time in every run; the ack is then awaited in
        wall time with SITL held (it was sent during those steps), for ACK_WAIT_WALL_S before
        one more frame is stepped (counted in ``ack_extra_frames``: the run may not repeat).

        Raises:
            OwnshipFault: no ack, or (unless refused_ok) not MAV_RESULT_ACCEPTED.
        """
        adapter, physics = self.adapter, self.physics
        assert adapter is not None and physics is not None and adapter.vehicle is not None
        vehicle = adapter.vehicle
        target = int(getattr(adapter, "_target_system", 1))
        p7 = (tuple(float(x) for x in params) + (0.0,) * 7)[:7]
        msg = vehicle.message_factory.command_long_encode(target, 1, command, 0, *p7)
        seen = len(self._acks)
        self._milestone()
        self._deliver(lambda: vehicle.send_mavlink(msg), len(msg.pack(vehicle.message_factory)))
        self._step_for(COMMAND_STEP_S)
        for attempt in range(20):
            deadline = time.monotonic() + (ACK_WAIT_WALL_S if attempt == 0 else 2.0)
            while time.monotonic() < deadline:
                for cmd, result in self._acks[seen:]:
                    if cmd == command:
                        if result != _MAV_RESULT_ACCEPTED and not refused_ok:
                            raise OwnshipFault(kind, f"autopilot refused {what} (MAV_RESULT "
                                               f"{result})" + self._recent_text())
                        return result
                why = self._process_check()
                if why:
                    raise OwnshipFault(OwnshipFaultKind.PROCESS_EXITED, why)
                time.sleep(0.005)
            _LOG.warning("lockstep: no ack for %s within %g s (wall): stepping one frame (this "
                         "run may not repeat another bit for bit)", what, ACK_WAIT_WALL_S)
            self._step_for(physics.dt_s)
            self.ack_extra_frames += 1
        raise OwnshipFault(kind, f"{what}: no COMMAND_ACK" + self._recent_text())

    def _lockstep_goto(self, p_ned: np.ndarray, yaw_rad: float) -> None:
        """Fly to a site-NED position and heading in lockstep; settled by the truth.

        The position target is re-sent every second of physics time; settled means within
        1 m, below 0.5 m/s and within 5 deg of the heading (as the adapter's goto).
        """
        adapter, physics = self.adapter, self.physics
        assert adapter is not None and physics is not None
        target = np.asarray(p_ned, dtype=float)
        s = physics.truth()
        limit = physics.time_s + self.config.timeouts.goto_ap_s + float(
            np.linalg.norm(np.array(s[0:3]) - target)) / 2.0
        next_send = physics.time_s
        while True:
            if physics.time_s >= next_send:
                self._deliver(lambda: adapter.send_position(target, yaw_rad), self._target_len())
                next_send += 1.0
            self._step_for(CHECK_PERIOD_S)
            s = physics.truth()
            dyaw = (s[8] - yaw_rad + math.pi) % (2 * math.pi) - math.pi
            if (math.dist(s[0:3], target) < 1.0 and math.hypot(*s[3:6]) < 0.5
                    and abs(dyaw) < math.radians(5.0)):
                return
            if physics.time_s > limit:
                raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                                   f"reaching {np.round(target, 1).tolist()}: not within "
                                   f"{limit:.0f} s of physics time" + self._recent_text())

    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float, tick: int) -> None:
        """Fly to p_ned (3,) m at v_ned (3,) m/s, heading yaw_rad; that moment is tick."""
        if self._closed:
            raise OwnshipFault(OwnshipFaultKind.PROCESS_EXITED, "this ownship was closed")
        p = np.asarray(p_ned, dtype=float)
        v = np.asarray(v_ned, dtype=float)
        speed = float(np.linalg.norm(v))
        p_run = p - v * self.config.runup_s if speed >= 0.5 else p.copy()
        try:
            self._wall0 = time.monotonic()
            if self.adapter is None:
                self._start(p_run, yaw_rad, height_m=-float(p_run[2]))
            assert self.adapter is not None and self.physics is not None
            self._milestone()
            self._lockstep_goto(p_run, yaw_rad)
            self._milestone()
            # lockstep from here: hold, then run up to the start plane
            self._hold(p_run, yaw_rad, self.config.settle_s)
            self._milestone()
            if speed >= 0.5:
                self._run_up(p, v)
            self._milestone()
            self._frame0 = self.physics.frames
            self._t0 = self.physics.time_s
            self._tick0 = tick
        except LockstepError as err:
            self.close()
            raise self._fault(err) from err
        except SitlProcessError as err:  # SITL died or never got ready: a fault like any other
            self.close()
            raise OwnshipFault(OwnshipFaultKind.PROCESS_EXITED, str(err)) from err
        except BaseException:  # a fault, Ctrl-C or a bug: never leave SITL running
            self.close()
            raise

    def _fault(self, err: LockstepError) -> OwnshipFault:
        why = self._process_check()
        if why is not None:
            return OwnshipFault(OwnshipFaultKind.PROCESS_EXITED, why)
        return OwnshipFault(OwnshipFaultKind.LINK_LOST, f"lockstep physics: {err}")

    def _step_for(self, seconds: float) -> None:
        assert self.physics is not None
        with self._on_lockstep_cpu():
            self.physics.run_until(self.physics.time_s + seconds,
                                   self.config.frame_wall_timeout_s, self._process_check)

    def _hold(self, p_ned: np.ndarray, yaw_rad: float, seconds: float) -> None:
        """Hold a position target for seconds of physics time (lockstep)."""
        assert self.adapter is not None
        self._deliver(lambda: self.adapter.send_position(p_ned, yaw_rad),  # type: ignore[union-attr]
                      self._target_len())
        self._step_for(seconds)

    def _run_up(self, p: np.ndarray, v: np.ndarray) -> None:
        """Stream v (lockstep) until the truth crosses the start plane (stops at that frame)."""
        physics = self.physics
        assert physics is not None
        v_hat = v / float(np.linalg.norm(v))
        setpoint = VelocitySetpoint(v_ned=v.copy(), yaw_rate_rad_s=0.0)
        t_limit = physics.time_s + 3.0 * self.config.runup_s + 20.0
        frames_per_setpoint = round(SETPOINT_PERIOD_S * physics.rate_hz)
        n = 0
        while True:
            if n % frames_per_setpoint == 0:
                self._send(setpoint)
            self._step_for(physics.dt_s)
            n += 1
            s = physics.truth()
            if (s[0] - p[0]) * v_hat[0] + (s[1] - p[1]) * v_hat[1] + (s[2] - p[2]) * v_hat[2] >= 0:
                return
            if physics.time_s > t_limit:
                raise OwnshipFault(OwnshipFaultKind.STALE_STATE,
                                   "run-up did not reach the start point in time")

    def _target_len(self) -> int:
        """Bytes of one SET_POSITION_TARGET_LOCAL_NED on this link.

        Constant: its last byte (the frame) is never zero, so MAVLink 2 never truncates it.
        """
        if self._spt_len is None:
            vehicle = self.adapter.vehicle if self.adapter is not None else None
            if vehicle is None:
                return 1
            mav = vehicle.message_factory
            msg = mav.set_position_target_local_ned_encode(0, 1, 1, 1, 1479, 0, 0, 0, 1, 1, 1,
                                                           0, 0, 0, 0, 1)
            self._spt_len = len(msg.pack(mav))
        return self._spt_len

    def _out_queue(self) -> object | None:
        """DroneKit's queue of messages not yet written to the link (None if unknown)."""
        vehicle = self.adapter.vehicle if self.adapter is not None else None
        return getattr(getattr(vehicle, "_handler", None), "out_queue", None)

    def _relay(self) -> object | None:
        """The netns pty relay of the SITL process (None in loopback isolation)."""
        return getattr(self.process, "_relay", None)

    def _pty_slave(self) -> int | None:
        pty = getattr(self.process, "_pty_fds", None)  # (master, slave) of the netns pty
        return pty[1] if pty else None

    def _link_idle(self) -> bool:
        """Nothing on its way to SITL: DroneKit's queue, the relay and SITL's input are empty."""
        queue = self._out_queue()
        if queue is not None and not queue.empty():  # type: ignore[attr-defined]
            return False
        relay = self._relay()
        if relay is not None and getattr(relay, "_to_pty", b""):
            return False
        slave = self._pty_slave()
        return slave is None or _tty_inq(slave) == 0

    def _quiesce_link(self, wall_s: float) -> bool:
        """Wait (SITL running free) until the link has been idle for QUIET_FOR_S; False on timeout.

        In the first run of a Python process the boot's by-index parameter requests can still
        be in DroneKit's queue when the free run ends (its writer thread starved while the
        free-run thread answers frames flat out); trickling into SITL during the lockstep
        part at wall-clock frames, they made that run differ from the later ones.
        """
        deadline = time.monotonic() + wall_s
        quiet_since: float | None = None
        while True:
            now = time.monotonic()
            if self._link_idle():
                if quiet_since is None:
                    quiet_since = now
                elif now - quiet_since >= QUIET_FOR_S:
                    return True
            else:
                quiet_since = None
            if now > deadline:
                _LOG.warning("lockstep: the adapter's traffic had not all reached SITL within "
                             "%g s (wall): this run may not repeat another bit for bit", wall_s)
                return False
            if self.physics is not None:
                self.physics.check_free_run()
            time.sleep(0.002)

    def _deliver(self, send: Callable[[], None], nbytes: int) -> None:
        """Send a MAVLink message of nbytes (send()) so that SITL reads it at a reproducible frame.

        Waits until SITL is blocked on the physics (its next frame queued), sends, then waits
        until the bytes are in SITL's serial input: in "netns" isolation, until the relay of
        :mod:`sitl.ardupilot.process` has written them to the pty (its byte count grown by
        nbytes, nothing of it still pending) and the input queue of the pty slave (TIOCINQ)
        holds all that the relay wrote since; in "loopback" isolation, until DroneKit's
        output queue has drained (plus 0.5 ms for its writer thread). SITL then reads them
        when the next frame is answered. Bytes beyond nbytes that the relay wrote meanwhile
        (traffic from elsewhere in the adapter, reaching SITL at a wall-clock frame) are
        counted in ``stray_bytes``: such a run may not repeat. With the pty writer installed
        (netns isolation, lockstep running) the message is handed to the next frame instead
        (:meth:`_deliver_at_next_frame`: the same frame, two waits fewer). The thread CPU
        time of each delivery is added to ``delivery_cpu_ns``.
        """
        cpu0 = time.thread_time_ns()
        physics = self.physics
        writer = self._pty_writer
        if physics is not None and writer is not None:
            self._deliver_at_next_frame(physics, writer, send, nbytes)
            self.deliveries += 1
            self.delivery_cpu_ns += time.thread_time_ns() - cpu0
            return
        on_time = True
        if physics is not None:
            on_time = physics.wait_sitl_waiting(DELIVER_WALL_S)
        slave = self._pty_slave()
        relay = self._relay()
        queued_before = _tty_inq(slave) if slave is not None else 0
        relayed_before = int(getattr(relay, "bytes_in", 0))
        send()
        if slave is not None:
            arrived = _wait_in_serial_input(self, slave, relay, queued_before, relayed_before,
                                            nbytes)
            on_time = on_time and arrived
        else:
            deadline = time.monotonic() + DELIVER_WALL_S
            queue = self._out_queue()
            while queue is not None and not queue.empty() and time.monotonic() < deadline:  # type: ignore[attr-defined]
                time.sleep(0.00005)
            time.sleep(0.0005)
            on_time = on_time and (queue is None or queue.empty())  # type: ignore[attr-defined]
        if not on_time:
            _count_late_delivery(self)
        self.deliveries += 1
        self.delivery_cpu_ns += time.thread_time_ns() - cpu0

    def _deliver_at_next_frame(self, physics: LockstepPhysics, writer: _PtyWriter,
                               send: Callable[[], None], nbytes: int) -> None:
        """_deliver with the pty writer installed: encode now, write at the next frame.

        ``send()`` encodes the message into the writer's ``pending`` bytes (faults of the link
        are raised here, in the caller); the physics then writes them when it has stepped the
        next frame, before answering it (:attr:`LockstepPhysics.before_reply`: SITL is
        blocked on that answer), and waits until they are in SITL's serial input. SITL reads
        them when that frame is answered: the frame the former path (wait until SITL's next
        frame is queued, write, wait) handed them to, without its two extra waits. Two
        messages before a frame is stepped go together, in order.
        """
        writer.held = True
        try:
            send()
        finally:
            writer.held = False
        data = bytes(writer.pending)
        writer.pending.clear()
        if len(data) != nbytes:
            _LOG.warning("lockstep: a delivery of %d byte(s) encoded to %d", nbytes, len(data))
        earlier = physics.before_reply
        if isinstance(earlier, _FrameDelivery):
            earlier.data += data
            return
        physics.before_reply = _FrameDelivery(self, writer.relay, data)

    def _send(self, setpoint: VelocitySetpoint) -> None:
        adapter = self.adapter
        if adapter is None:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "the lockstep ownship is not running")
        # SITL is silent while the loop holds its clock: wall-time silence is no lost link here
        self._deliver(lambda: adapter.send_velocity(setpoint, silence_is_loss=False),
                      self._target_len())

    def send_setpoint(self, setpoint: VelocitySetpoint, tick: int) -> None:
        """Send a velocity + yaw-rate setpoint; it reaches SITL before the physics steps on."""
        try:
            self._send(setpoint)
        except OwnshipFault:
            self.close()
            raise

    def _frame_for(self, tick: int, rate_hz: int) -> int:
        """The first physics frame at or after the tick (exact integer arithmetic)."""
        if self._t0 is None:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE, "reset() was not called")
        return self._frame0 + -(-(tick - self._tick0) * rate_hz // TICK_HZ)

    def advance_to(self, tick: int) -> None:
        """Step the lockstep physics (and so SITL) until its time reaches the tick."""
        if self.physics is None or self._closed:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "the lockstep ownship is not running")
        try:
            with self._on_lockstep_cpu():
                self.physics.run_to_frame(self._frame_for(tick, self.physics.rate_hz),
                                          self.config.frame_wall_timeout_s, self._process_check)
        except LockstepError as err:
            fault = self._fault(err)
            self.close()
            raise fault from err

    def odometry(self) -> OwnshipOdometry:
        """The X6's truth at the current physics time; time_s on the encounter clock."""
        if self.physics is None or self._t0 is None:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE, "the lockstep ownship is not running")
        s = self.physics.truth()
        return OwnshipOdometry(
            time_s=self._tick0 / TICK_HZ + (self.physics.time_s - self._t0),
            p_ned=np.array(s[0:3]), v_ned=np.array(s[3:6]), euler_rad=np.array(s[6:9]),
            omega_body=np.array(s[9:12]))

    def link_stats(self) -> dict[str, int] | None:
        """The link counters of SitlOwnshipBase plus the lockstep's repeatability counters.

        ``lockstep_ack_extra_frames`` and ``lockstep_late_deliveries`` (0 in a run that
        repeats), ``lockstep_setup_start_s`` (SETUP_START_S unless the boot was slow) and the
        physics link's ``lockstep_frames_repeated`` / ``_lost`` / ``_restarts``.
        """
        stats = super().link_stats()
        if stats is None:
            return None
        stats["lockstep_ack_extra_frames"] = self.ack_extra_frames
        stats["lockstep_late_deliveries"] = self.late_deliveries
        stats["lockstep_stray_bytes"] = self.stray_bytes
        stats["lockstep_link_quiet"] = int(self.link_quiet)
        if self.lockstep_start_s is not None:
            stats["lockstep_setup_start_s"] = round(self.lockstep_start_s)
        if self.physics is not None:
            p = self.physics.stats()
            stats.update(lockstep_frames_repeated=p.repeated, lockstep_frames_lost=p.lost,
                         lockstep_restarts=p.restarts)
        return stats

    @property
    def physics_time_s(self) -> float | None:
        """The lockstep clock (physics = SITL time since SITL started), s."""
        return None if self.physics is None else self.physics.time_s

    def _before_link_closes(self, adapter: DroneKitAdapter | None) -> None:
        """Let the physics run free (it answers while DroneKit closes: SITL not stuck mid-frame).

        DroneKit's own writer and the loop thread's CPUs are put back first (see
        :meth:`_write_direct_to_pty`, :meth:`_share_one_cpu`).
        """
        if self._mav_file is not None:
            mav, file = self._mav_file
            mav.file = file  # type: ignore[attr-defined]
            self._mav_file = None
            self._pty_writer = None
        self._restore_affinity()
        if self.physics is not None:
            self.physics.before_reply = None  # a delivery not yet written: nobody reads it now
            with contextlib.suppress(LockstepError):
                self.physics.start_free_run()

    def _after_sitl_stops(self) -> None:
        """Close the physics socket."""
        if self.physics is not None:
            self.physics.close()
