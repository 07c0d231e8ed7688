"""One flight's intruder trajectories, recorded once and replayed to the flights that share them.

The intruders of the built-in encounters are open loop: each flies its course-hold from its
start, in its own JSBSim instance with its own turbulence seed, whatever the ownship does. So
the flights of one card, run index and seed that differ only in what never reaches an
intruder's physics (the policy, the weather preset: it only changes the perception) fly the
same intruder trajectories, bit for bit. A batch worker flies such a group with one
:class:`IntruderTape`: the first flight flies the intruders in JSBSim and records them, the
others replay them without JSBSim (:func:`encounters.core.loop.run_encounter`'s
``intruder_tape``).

What is replayed is exactly what the loop reads from an intruder: the 12 truth floats after
every physics step (:meth:`aircraft.Airframe.read_state_floats`), the full
:class:`aircraft.AircraftState` where perception samples it (the state current at each
perception tick) and the airframe's dimensions. A tape is replayed only to a flight whose
intruder inputs are equal to the recording's (:func:`tape_key`: the flown intruder cards,
their starts, the site, the wind, the physics and perception periods, the turbulence seeds
and the run's end tick) and only once the recording flight reached its end tick; otherwise
the flight flies its intruders live and records them afresh. Intruders with a manoeuvre
schedule are never taped: a range or time-to-CPA trigger reads the ownship (closed loop).
"""

from __future__ import annotations

import pickle
from collections.abc import Sequence

from aircraft import AircraftState
from aircraft.state import AirframeDimensions


def tape_key(parts: Sequence[object]) -> bytes:
    """The identity of what an intruder's flight depends on, as bytes (exact, no rounding).

    ``parts`` are picklable values (cards, numpy arrays, ints); numpy arrays pickle their raw
    bytes, so two keys are equal only if every input is equal bit for bit.
    """
    return pickle.dumps(tuple(parts), protocol=4)


class IntruderTape:
    """The intruder trajectories of one recorded flight (empty until a flight records it).

    Attributes:
        key: :func:`tape_key` of the recording flight's intruder inputs (b"" when empty).
        complete: the recording flight reached its end tick (only then is it replayed).
        dimensions: each intruder's dimensions.
        floats: per intruder, the 12 truth floats after each physics step (index 0: the start).
        states: per intruder, physics step index -> the full truth state at that step.
        replays: how many flights have replayed this tape.
    """

    def __init__(self) -> None:
        self.key = b""
        self.complete = False
        self.dimensions: list[AirframeDimensions] = []
        self.floats: list[list[tuple[float, ...]]] = []
        self.states: list[dict[int, AircraftState]] = []
        self.replays = 0

    def can_replay(self, key: bytes) -> bool:
        """True when a complete recording of the same intruder inputs is held."""
        return self.complete and key == self.key

    def start_recording(self, key: bytes, n_intruders: int) -> None:
        """Drop what is held and record a new flight with these inputs."""
        self.key, self.complete, self.replays = key, False, 0
        self.dimensions = []
        self.floats = [[] for _ in range(n_intruders)]
        self.states = [{} for _ in range(n_intruders)]


class RecordingIntruder:
    """A live airframe that writes what the loop reads of it to a tape.

    Args:
        airframe: the JSBSim intruder (reset and commanded).
        tape: the tape being recorded (:meth:`IntruderTape.start_recording` called).
        index: this intruder's index in the card.
        state_steps: physics step indices whose full state perception may sample.
    """

    def __init__(self, airframe: object, tape: IntruderTape, index: int,
                 state_steps: frozenset[int]) -> None:
        self.airframe = airframe
        self.dimensions = airframe.dimensions  # type: ignore[attr-defined]
        self._floats = tape.floats[index]
        self._states = tape.states[index]
        self._state_steps = state_steps
        self._step = 0
        tape.dimensions.append(self.dimensions)
        self._record()

    def _record(self) -> None:
        self._floats.append(self.airframe.read_state_floats())  # type: ignore[attr-defined]
        if self._step in self._state_steps:
            self._states[self._step] = self.airframe.state()  # type: ignore[attr-defined]

    def step(self) -> None:
        """Advance the airframe one physics step and record its state."""
        self.airframe.step()  # type: ignore[attr-defined]
        self._step += 1
        self._record()

    def read_state_floats(self) -> tuple[float, ...]:
        """The 12 truth floats after the latest step (as recorded)."""
        return self._floats[self._step]

    def state(self) -> AircraftState:
        """The full truth state now (recorded where perception samples it)."""
        state = self._states.get(self._step)
        return state if state is not None else self.airframe.state()  # type: ignore[attr-defined]


class ReplayedIntruder:
    """An intruder read back from a complete tape: no JSBSim, the same values bit for bit.

    Each replayed state is a copy, so no flight can change another's through its arrays.
    """

    def __init__(self, tape: IntruderTape, index: int) -> None:
        self.dimensions = tape.dimensions[index]
        self._floats = tape.floats[index]
        self._states = tape.states[index]
        self._step = 0

    def step(self) -> None:
        """Move to the next recorded physics step."""
        self._step += 1

    def read_state_floats(self) -> tuple[float, ...]:
        """The recorded 12 truth floats of this step."""
        return self._floats[self._step]

    def state(self) -> AircraftState:
        """A copy of the recorded full state of this step."""
        s = self._states[self._step]
        return AircraftState(s.time_s, s.p_ned.copy(), s.v_ned.copy(), s.euler_rad.copy(),
                             s.omega_body.copy(), s.rotor_speed_rad_s.copy())


def state_steps(end_tick: int, perception_period: int, physics_period: int) -> frozenset[int]:
    """Physics step indices current at the perception ticks of [0, end_tick].

    The loop samples the intruders at tick T before that tick's physics step, so it sees the
    state of step T // physics_period.
    """
    return frozenset(t // physics_period for t in range(0, end_tick + 1, perception_period))
