"""Lockstep SITL against a real ArduCopter SITL binary (``VISAFE_ARDUCOPTER``).

ArduCopter (``--model JSON:127.0.0.1``) flies the JSBSim X6 through the project's JSON physics.
Run with e.g. ``VISAFE_ARDUCOPTER=/path/to/arducopter python3 -m pytest -m sitl -s
tests/integration/test_lockstep_sitl.py`` (``-s`` prints the measured figures); the default
parameter files are found beside the binary's source tree or in ``VISAFE_SITL_PARAMS``.

Reference for the 0 -> 10 m/s GUIDED step: ArduCopter's built-in hexa physics reaches
10 / 50 / 90 % at 0.9 / 2.4 / 4.6 s and a steady 10.05 m/s; the lockstep X6 must be within
0.5 s of each (and 0.3 m/s of the steady speed).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from aircraft.geodesy import Site
from sitl.ardupilot.process import exposed_sockets, list_sockets
from sitl.lockstep import ArduPilotLockstepOwnship, LockstepOwnshipConfig
from sitl.ownship import TICK_HZ, OwnshipFault, OwnshipFaultKind, VelocitySetpoint

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(not os.environ.get("VISAFE_ARDUCOPTER"),
                       reason="VISAFE_ARDUCOPTER is not set (no ArduCopter SITL binary)"),
]

NARDO = Site("Nardo Airfield", 40.583400556, -79.899774722, 300.0)
PARAMS = Path(os.environ["VISAFE_SITL_PARAMS"]) if os.environ.get("VISAFE_SITL_PARAMS") else None
P_HOVER = np.array([0.0, 0.0, -30.0])
STEP_REFERENCE_S = {0.1: 0.9, 0.5: 2.4, 0.9: 4.6}
STEADY_REFERENCE_MPS = 10.05


@pytest.fixture(scope="class")
def ownship() -> Iterator[ArduPilotLockstepOwnship]:
    own = ArduPilotLockstepOwnship(LockstepOwnshipConfig(site=NARDO, params_dir=PARAMS,
                                                         instance=11))
    with own:
        own.reset(P_HOVER, np.zeros(3), 0.0, tick=0)
        yield own
    assert own.process is not None and not own.process.running()


class TestTakeoffHoverStep:
    """One SITL (class scope): take-off, hover, then the GUIDED step from that hover."""

    def test_arms_takes_off_and_hovers(self, ownship: ArduPilotLockstepOwnship) -> None:
        assert "lockstep" in ownship.autopilot_version
        assert ownship.autopilot_version.startswith("ArduCopter V4.")
        physics, process = ownship.physics, ownship.process
        assert physics is not None and process is not None and process.pid is not None
        assert physics.stats().liftoffs == 1 and not physics.grounded
        # nothing listens beyond loopback: SITL's sockets (its JSON client included) and the
        # physics socket live in SITL's private namespace (or on 127.0.0.1 in loopback mode)
        assert exposed_sockets(process.pid) == [] or process.isolation == "loopback"
        if process.isolation == "netns":
            assert any(s.proto == "udp" for s in list_sockets(process.pid))
        worst = 0.0
        for tick in range(5, 10 * TICK_HZ + 1, 5):  # 10 s holding the position target
            ownship.advance_to(tick)
            worst = max(worst, float(np.linalg.norm(ownship.odometry().p_ned - P_HOVER)))
        print(f"\nhover: worst 3-D error over 10 s {worst:.3f} m")
        assert worst < 0.5
        stats = physics.stats()
        assert stats.lost == 0 and stats.restarts == 0 and stats.bad_packets == 0


    def test_guided_step_response(self, ownship: ArduPilotLockstepOwnship) -> None:
        tick0 = 10 * TICK_HZ
        ownship.advance_to(tick0)
        physics = ownship.physics
        assert physics is not None
        setpoint = VelocitySetpoint(np.array([10.0, 0.0, 0.0]), 0.0)
        t, speed = [], []
        for tick in range(tick0, tick0 + 15 * TICK_HZ, 5):
            if (tick - tick0) % 12 == 0:  # 50 Hz setpoints, as the encounter loop sends them
                ownship.send_setpoint(setpoint, tick)
            ownship.advance_to(tick + 5)
            odo = ownship.odometry()
            # one clock: the physics is at the tick or less than one frame past it
            lead = odo.time_s - (tick + 5) / TICK_HZ
            assert -1e-9 <= lead < physics.dt_s
            t.append((tick + 5 - tick0) / TICK_HZ)
            speed.append(float(np.hypot(odo.v_ned[0], odo.v_ned[1])))
        ts, vs = np.array(t), np.array(speed)
        times = {f: float(ts[np.argmax(vs >= f * 10.0)]) for f in STEP_REFERENCE_S}
        steady = float(vs[ts > 10.0].mean())
        print(f"\nstep 0->10 m/s: 10/50/90 % at {times[0.1]:.2f}/{times[0.5]:.2f}/{times[0.9]:.2f} s "
              f"(ref 0.9/2.4/4.6), steady {steady:.3f} m/s (ref 10.05), peak {vs.max():.3f}")
        for frac, ref in STEP_REFERENCE_S.items():
            assert abs(times[frac] - ref) <= 0.5, (frac, times[frac], ref)
        assert abs(steady - STEADY_REFERENCE_MPS) <= 0.3


    def test_sitl_killed_is_a_fault_not_a_hang(self, ownship: ArduPilotLockstepOwnship) -> None:
        """Runs last in the class: SIGKILL the binary mid-flight; the next steps fault fast."""
        process = ownship.process
        assert process is not None and process.pid is not None
        pid = process.pid
        tick = 30 * TICK_HZ
        ownship.advance_to(tick)
        os.kill(pid, signal.SIGKILL)
        wall0 = time.monotonic()
        with pytest.raises(OwnshipFault) as info:
            for k in range(1, 100_000):
                ownship.advance_to(tick + 5 * k)
        assert info.value.kind in (OwnshipFaultKind.PROCESS_EXITED, OwnshipFaultKind.LINK_LOST)
        assert time.monotonic() - wall0 < 15.0
        assert not process.running()
        stat = Path(f"/proc/{pid}/stat")
        assert not stat.exists() or " Z " in stat.read_text()


def _encounter(card_id: str, policy: str, instance: int) -> tuple[object, np.ndarray]:
    from encounters.core.autopilots import ownship_factory
    from encounters.core.cards import load_card
    from encounters.core.loop import run_encounter

    factory = ownship_factory("ardupilot-lockstep", None, PARAMS, instance=instance)
    run = run_encounter(load_card(card_id), policy, 0, ownship_factory=factory)
    return run, run.log.as_array()


@pytest.mark.parametrize(("card_id", "policy", "repeats"), [("E1", "nominal", 3),
                                                             ("E4", "visafe", 3)])
def test_same_card_and_seed_repeat_bit_for_bit(card_id: str, policy: str, repeats: int,
                                                tmp_path: Path) -> None:
    """Same binary, card and seed: the same result.json bytes and the same trajectory.

    The first run of a process used to differ from the later ones (E1 nominal: 0.8-5 mm; one
    E4 ViSafe run in about seven: 72.6 m against 72.82 m) while SITL ran at --speedup 1000.
    A first run also differed under CPU load (0.5-3 mm) while DroneKit's parameter watchdog, lost
    with pymavlink's MAVLink 2 switch, kept asking for parameters at wall-clock frames; it is now
    removed from DroneKit's loop (sitl.ardupilot.adapter.disable_param_watchdog).
    """
    from encounters.core.outputs import write_run_outputs

    runs = [_encounter(card_id, policy, 12) for _ in range(repeats)]
    blobs = []
    for k, (run, _log) in enumerate(runs):
        out = tmp_path / f"run{k}"
        write_run_outputs(run, out)  # type: ignore[arg-type]
        blobs.append(((out / "result.json").read_bytes(),
                      (out / "trajectory.parquet").read_bytes()))
        link = run.link_stats  # type: ignore[attr-defined]
        assert link["lockstep_ack_extra_frames"] == 0 and link["lockstep_late_deliveries"] == 0
        assert link["lockstep_setup_start_s"] == 90
        assert link["mavlink_packets_lost"] == 0 and link.get("relay_bytes_dropped", 0) == 0
    first, log0 = runs[0]
    print(f"\n{card_id} {policy} x{repeats}: separation minimum "
          f"{first.result.separation_min_m!r} m")  # type: ignore[attr-defined]
    for (run, log), blob in zip(runs[1:], blobs[1:], strict=True):
        assert log.shape == log0.shape
        assert np.array_equal(log, log0, equal_nan=True)
        assert run.result.to_json() == first.result.to_json()  # type: ignore[attr-defined]
        assert blob == blobs[0]  # result.json and trajectory.parquet, byte for byte


@pytest.mark.parametrize(("card_id", "instance"), [("E1", 13), ("E4", 14)])
def test_visafe_completes(card_id: str, instance: int) -> None:
    from encounters.core.results import Outcome

    run, _ = _encounter(card_id, "visafe", instance)
    r = run.result  # type: ignore[attr-defined]
    print(f"\n{card_id} visafe: {r.outcome.value}, separation minimum {r.separation_min_m:.1f} m, "
          f"HROC {r.hroc_mps:.2f} m/s")
    assert "lockstep" in r.autopilot
    assert r.outcome in (Outcome.CLEAR, Outcome.INFEASIBLE), r.message
    assert r.separation_min_m > run.card.cbf.d_thr_m  # type: ignore[attr-defined]
