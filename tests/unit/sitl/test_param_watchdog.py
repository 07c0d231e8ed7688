"""DroneKit's parameter watchdog stays off, even after pymavlink replaces ``master.mav``.

pymavlink swaps in a new MAVLink object when the first MAVLink 2 packet of a process arrives;
an override on the old object was lost, and in the first lockstep run of a process the
watchdog's PARAM_REQUEST_READs reached SITL at wall-clock frames (the run did not repeat).
"""

from __future__ import annotations

import time

import dronekit.vehicle as dk_vehicle

from sitl.ardupilot.adapter import _is_param_watchdog, disable_param_watchdog


class _Mav:
    def __init__(self) -> None:
        self.sent: list[tuple[object, ...]] = []

    def param_request_read_send(self, *args: object) -> None:
        self.sent.append(args)

    def __getattr__(self, name: str) -> object:  # heartbeat_send and the other senders
        return lambda *args, **kwargs: None


class _Master:
    def __init__(self) -> None:
        self.mav = _Mav()


class _Handler:
    def __init__(self) -> None:
        self.loop_listeners: list[object] = []
        self.message_listeners: list[object] = []
        self.master = _Master()

    def forward_loop(self, fn: object) -> None:
        self.loop_listeners.append(fn)

    def forward_message(self, fn: object) -> None:
        self.message_listeners.append(fn)


def _vehicle_missing_parameters() -> tuple[dk_vehicle.Vehicle, _Handler]:
    handler = _Handler()
    vehicle = dk_vehicle.Vehicle(handler)  # type: ignore[arg-type]
    # DroneKit's bookkeeping after a PARAM_VALUE of a 3-parameter list: two still missing
    vehicle._params_start = True
    vehicle._params_set = [object(), None, None]
    vehicle._params_last = time.monotonic() - 10.0
    return vehicle, handler


def _run_loop(handler: _Handler) -> None:
    for fn in list(handler.loop_listeners):
        fn(None)  # type: ignore[operator]


def test_the_watchdog_sends_without_the_fix() -> None:
    _vehicle, handler = _vehicle_missing_parameters()
    assert sum(_is_param_watchdog(fn) for fn in handler.loop_listeners) == 1
    _run_loop(handler)
    assert len(handler.master.mav.sent) == 2  # the two missing indices, on its wall clock


def test_disabled_watchdog_survives_a_new_mavlink_object() -> None:
    vehicle, handler = _vehicle_missing_parameters()
    assert disable_param_watchdog(vehicle) == 1
    assert not any(_is_param_watchdog(fn) for fn in handler.loop_listeners)
    handler.master.mav = _Mav()  # what pymavlink does on the first MAVLink 2 packet
    _run_loop(handler)
    assert handler.master.mav.sent == []
    assert disable_param_watchdog(vehicle) == 0  # idempotent
