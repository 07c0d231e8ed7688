"""The stack under test as a separate program: the simulator's side of ``visafe-companion/1``.

The card's ``stack.companion`` is a command line (split like a shell would, no shell). The
simulator binds a ZeroMQ REQ socket on a free loopback TCP port, starts the command with the
endpoint in the environment variable ``VISAFE_COMPANION_ENDPOINT`` (the companion connects a
REP socket to it) and talks to it in lockstep: every request waits for its answer, so a
companion run repeats bit for bit. The messages are in visafe/stack/COMPANION.md.

What the companion replaces: the tracker and the avoidance. In ``surrogate`` perception it
gets, at every fusion tick, the image tracks the sensor model released by then (after the
card's latency) with the odometry, and answers its intruder estimates (the loop uses the
confirmed ones); in ``rendered`` perception it replaces the detector too: it gets each camera
frame the pipeline renders (raw uint8 pixels after a JSON header with the camera's
intrinsics and extrinsics and the previous frame's time, or null on a camera's first frame or
on resuming) and answers that frame's image tracks, which then take the in-process path
(latency, the surrogate's false alarms of the frames not rendered, then ``tracks``); in
``truth`` perception there is no tracker: it gets the exact estimates with every control
request. At every control tick it gets the odometry, the route follower's nominal input
u_nom and the estimates, and answers the certified input.

Faults: no answer within ``stack.companion_timeout_s``, a companion that exits, or an answer
that is not the format raise StackError (the loop ends the run as STACK_FAULT with the
message, its last line of stderr included). :meth:`Companion.close` always ends the process
(and its process group): a polite ``bye``, then SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from visafe.stack import AvoidanceSetup, CameraFrame, DetectorSetup, StackError, TrackerSetup, wire
from visafe.stack.messages import AvoidanceCommand
from visafe.types import CameraModel, ImageTrack, IntruderEstimate, Odometry

POLL_S = 0.05  # how often a wait checks that the companion is still running, s
STOP_WAIT_S = 2.0  # how long close() waits after bye and after SIGTERM, s


class Companion:
    """One companion process of one run (see the module docstring).

    Args:
        command: the command line (``stack.companion``).
        timeout_s: the longest wait for one answer, s.
        mode: the card's perception mode ("truth" or "surrogate").
        cameras: the active cameras (their intrinsics and extrinsics go in the hello).
    """

    api_version = 1

    def __init__(self, command: str, timeout_s: float, mode: str,
                 cameras: Sequence[CameraModel]) -> None:
        import zmq

        self._zmq = zmq
        self.command = command
        self.timeout_s = float(timeout_s)
        self.mode = mode
        self.cameras = tuple(cameras)
        self.tracker_setup: TrackerSetup | None = None
        self.detector_setup: DetectorSetup | None = None
        self.label = f"companion {command!r}"
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.REQ)
        self._sock.setsockopt(zmq.LINGER, 0)
        port = self._sock.bind_to_random_port("tcp://127.0.0.1")
        self.endpoint = f"tcp://127.0.0.1:{port}"
        self._stderr = tempfile.TemporaryFile()
        self._proc: subprocess.Popen[bytes] | None = None
        self._broken = False
        try:
            try:
                args = shlex.split(command)
            except ValueError as exc:
                raise StackError(f"companion {command!r}: not a command line: {exc}") from None
            if not args:
                raise StackError("companion '': empty command line")
            try:
                self._proc = subprocess.Popen(
                    args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    stderr=self._stderr,
                    env={**os.environ, "VISAFE_COMPANION_ENDPOINT": self.endpoint},
                    start_new_session=True)
            except OSError as exc:
                raise StackError(f"companion {command!r}: cannot start: {exc}") from None
        except StackError:
            self.close()
            raise

    # -- the detector role (rendered mode) -------------------------------------------------
    def detector(self, setup: DetectorSetup) -> Companion:
        """The detector part a rendered pipeline builds (this object; keeps the set-up)."""
        self.detector_setup = setup
        return self

    def detect(self, camera: CameraModel, previous: CameraFrame | None, current: CameraFrame,
               time_s: float) -> list[ImageTrack]:
        """``frame`` (header + raw pixels) -> ``image_tracks``: the companion's tracks of it."""
        image = np.ascontiguousarray(current.image)
        if image.dtype != np.uint8 or image.ndim != 2:
            raise StackError(f"{self.label}: frame of camera {camera.camera_id} is "
                             f"{image.dtype} {image.shape}; the wire carries (H, W) uint8")
        header = {"type": "frame", "time_s": wire.num(time_s), "camera": wire.camera_to_json(camera),
                  "capture_time_s": wire.num(current.time_s),
                  "previous_time_s": wire.num(previous.time_s) if previous is not None else None,
                  "height_px": int(image.shape[0]), "width_px": int(image.shape[1]),
                  "dtype": "uint8"}
        reply = self.request(header, "image_tracks", time_s, (image.data,))
        return self._reply_items(reply, "image_tracks", "frame", time_s,
                                 wire.image_track_from_json, "an array of image tracks")

    # -- the tracker role (surrogate and rendered modes) -----------------------------------
    def tracker(self, setup: TrackerSetup) -> Companion:
        """The tracker part a surrogate pipeline builds (this object; keeps the set-up)."""
        self.tracker_setup = setup
        return self

    def track(self, image_tracks: Sequence[ImageTrack], odometry: Odometry,
              time_s: float) -> list[IntruderEstimate]:
        """``tracks`` -> ``estimates``: the companion's estimates at ``time_s``."""
        reply = self.request({"type": "tracks", "time_s": wire.num(time_s),
                              "odometry": wire.odometry_to_json(odometry),
                              "image_tracks": [wire.image_track_to_json(t) for t in image_tracks]},
                             "estimates", time_s)
        return self._reply_items(reply, "estimates", "tracks", time_s, wire.estimate_from_json,
                                 "an array of estimates")

    # -- the avoidance role ----------------------------------------------------------------
    def start(self, avoidance: AvoidanceSetup) -> None:
        """Send the ``hello`` (mode, cameras, rates, the box and barrier parameters)."""
        noise = self.tracker_setup.fusion_noise if self.tracker_setup else None
        frame_period = self.tracker_setup.frame_period_s if self.tracker_setup else None
        hello = {
            "type": "hello", "protocol": wire.PROTOCOL, "mode": self.mode,
            "cameras": [wire.camera_to_json(c) for c in self.cameras],
            "frame_period_s": frame_period,
            "control_period_s": avoidance.control_period_s,
            "limits": dataclasses.asdict(avoidance.limits),
            "cbf": dataclasses.asdict(avoidance.cbf) if avoidance.cbf else None,
            "slack_weight": avoidance.slack_weight, "variant": avoidance.variant,
            "fusion_noise": dataclasses.asdict(noise) if noise is not None else None,
        }
        self.request(hello, "ready", 0.0)

    def certify(self, estimates: Sequence[IntruderEstimate], odometry: Odometry,
                u_nom: np.ndarray, time_s: float) -> AvoidanceCommand:
        """``control`` -> ``command``: the companion's certified input."""
        reply = self.request({"type": "control", "time_s": wire.num(time_s),
                              "odometry": wire.odometry_to_json(odometry),
                              "u_nom": wire.vec(u_nom),
                              "estimates": [wire.estimate_to_json(e) for e in estimates]},
                             "command", time_s)
        try:
            return wire.command_from_json(reply)
        except StackError as exc:
            raise StackError(f"{self._where('control', time_s)}: {exc}") from None

    def reset(self) -> None:
        """Nothing to forget here (one process per run)."""

    # -- transport -------------------------------------------------------------------------
    def _reply_items(self, reply: dict[str, Any], key: str, kind: str, time_s: float,
                     parse: Callable[[Any], Any], allowed: str) -> list[Any]:
        """The array ``key`` of a ``kind`` request's reply, each item parsed by ``parse``.

        Raises:
            StackError: ``key`` missing or not an array (``allowed`` says what is), or an item
                that ``parse`` refuses; the message names the request and its time.
        """
        where = self._where(kind, time_s)
        items = wire.field(reply, key, where)
        if not isinstance(items, list):
            raise StackError(f"{where}: {key} {items!r}; allowed: {allowed}")
        try:
            return [parse(item) for item in items]
        except StackError as exc:
            raise StackError(f"{where}: {exc}") from None

    def _where(self, kind: str, time_s: float) -> str:
        return f"companion {self.command!r}: answer to {kind!r} at t = {time_s:.3f} s"

    def _stderr_tail(self) -> str:
        self._stderr.seek(0)
        lines = [ln for ln in self._stderr.read()[-4000:].decode("utf-8", "replace").splitlines()
                 if ln.strip()]
        return f"; its last stderr line: {lines[-1].strip()}" if lines else ""

    def request(self, header: dict[str, Any], want: str, time_s: float,
                blobs: Sequence[Any] = ()) -> dict[str, Any]:
        """Send one request, wait (lockstep) for its answer of type ``want``; StackError on a fault."""
        zmq = self._zmq
        kind = header["type"]
        if self._broken:
            raise StackError(f"companion {self.command!r}: no longer usable")
        self._sock.send_multipart([json.dumps(header, allow_nan=False).encode(), *blobs],
                                  copy=False)
        deadline = time.monotonic() + self.timeout_s
        while not self._sock.poll(int(POLL_S * 1000), zmq.POLLIN):
            code = self._proc.poll() if self._proc is not None else None
            if code is not None:
                self._broken = True
                raise StackError(f"companion {self.command!r}: exited with code {code} before "
                                 f"answering {kind!r} at t = {time_s:.3f} s{self._stderr_tail()}")
            if time.monotonic() > deadline:
                self._broken = True
                raise StackError(f"companion {self.command!r}: no answer to {kind!r} at t = "
                                 f"{time_s:.3f} s within {self.timeout_s:g} s "
                                 f"(stack.companion_timeout_s){self._stderr_tail()}")
        frames = self._sock.recv_multipart()
        where = self._where(kind, time_s)
        try:
            reply = json.loads(frames[0].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            self._broken = True
            raise StackError(f"{where}: not a JSON header ({exc}); allowed: a "
                             f"{wire.PROTOCOL} message") from None
        if not isinstance(reply, dict) or reply.get("type") != want:
            got = reply.get("type") if isinstance(reply, dict) else type(reply).__name__
            if isinstance(reply, dict) and got == "error":
                raise StackError(f"{where}: the companion reported an error: "
                                 f"{reply.get('message', '')}")
            raise StackError(f"{where}: type {got!r}; allowed: {want!r}")
        return reply

    def close(self) -> None:
        """End the companion: ``bye`` (if it can still answer), SIGTERM, then SIGKILL."""
        proc = self._proc
        if proc is not None and proc.poll() is None and not self._broken:
            try:
                self._sock.send_multipart([json.dumps({"type": "bye"}).encode()])
                if self._sock.poll(int(STOP_WAIT_S * 1000), self._zmq.POLLIN):
                    self._sock.recv_multipart()
                proc.wait(STOP_WAIT_S)
            except (subprocess.TimeoutExpired, self._zmq.ZMQError):
                pass
        if proc is not None and proc.poll() is None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    proc.wait(STOP_WAIT_S)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if proc is not None:
            try:  # the rest of its process group (a shell wrapper's children)
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        self._proc = None
        self._sock.close(0)
        self._ctx.term()
        self._stderr.close()
