"""Track deletion: by time since the last update, by covariance, or by several rules."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

from visafe.fusion.predictor import Predictor
from visafe.fusion.states import FusionError, GaussianState, Track


class Deleter(ABC):
    """Decides which tracks to delete."""

    @abstractmethod
    def delete_tracks(self, tracks: Sequence[Track], time_s: float) -> list[Track]:
        """Return the tracks of ``tracks`` to delete at ``time_s``."""


class UpdateTimeDeleter(Deleter):
    """Deletes tracks with no measurement for a while.

    Args:
        tentative_timeout_s: a tentative track with no measurement for this long goes, s.
            Default 0.5 (four frames at 8 Hz).
        confirmed_timeout_s: the same for a confirmed track, s. Default 2.0 (the CBF keeps
            acting on a coasting track through short detection gaps).
    """

    def __init__(self, tentative_timeout_s: float = 0.5, confirmed_timeout_s: float = 2.0) -> None:
        if not (tentative_timeout_s > 0.0 and confirmed_timeout_s > 0.0):
            raise FusionError(
                f"tentative_timeout_s, confirmed_timeout_s: {tentative_timeout_s!r}, "
                f"{confirmed_timeout_s!r}; allowed: values > 0"
            )
        self._tentative = tentative_timeout_s
        self._confirmed = confirmed_timeout_s

    def delete_tracks(self, tracks: Sequence[Track], time_s: float) -> list[Track]:
        """Tracks whose last update is older than their timeout."""
        out = []
        for t in tracks:
            timeout = self._confirmed if t.confirmed else self._tentative
            if time_s - t.last_update_s > timeout:
                out.append(t)
        return out


def angular_sigma_rad(state: GaussianState) -> float:
    """1-sigma angular uncertainty of the line of sight of an angle state, rad."""
    x, P = state.xt, state.Pt
    ce = math.cos(x[1])
    return math.sqrt(P[0] * ce * ce + P[len(x) + 1])


class CovarianceDeleter(Deleter):
    """Deletes tracks whose predicted line of sight is too uncertain.

    Args:
        predictor: the angle predictor.
        max_sigma_rad: largest 1-sigma angular uncertainty kept, rad. Default 3 deg
            (half a camera gate; beyond it association is guesswork).
    """

    def __init__(self, predictor: Predictor, max_sigma_rad: float = math.radians(3.0)) -> None:
        if not max_sigma_rad > 0.0:
            raise FusionError(f"max_sigma_rad: {max_sigma_rad!r}; allowed: a value > 0")
        self._predictor = predictor
        self._max = max_sigma_rad

    def delete_tracks(self, tracks: Sequence[Track], time_s: float) -> list[Track]:
        """Return the tracks whose predicted angular 1-sigma exceeds the limit."""
        out = []
        for t in tracks:
            now = t.angle_now
            if now is None or now.time_s != time_s:
                now = self._predictor.predict(t.angle, time_s)
            if angular_sigma_rad(now) > self._max:
                out.append(t)
        return out


class DuplicateDeleter(Deleter):
    """Deletes the younger of two tracks that have become the same intruder.

    Two tracks are duplicates when their lines of sight at the latest fusion step are
    within ``max_angle_rad`` and their ranges within ``max_range_ratio`` of each other;
    the one with fewer measurements goes (a confirmed one outranks a tentative one).

    Args:
        predictor: the angle predictor (used when a track has no ``angle_now`` yet).
        max_angle_rad: default 0.5 deg (about 10 px at f = 1142 px).
        max_range_ratio: default 0.25.
    """

    def __init__(
        self,
        predictor: Predictor,
        max_angle_rad: float = math.radians(0.5),
        max_range_ratio: float = 0.25,
    ) -> None:
        if not (max_angle_rad > 0.0 and max_range_ratio > 0.0):
            raise FusionError(
                f"max_angle_rad, max_range_ratio: {max_angle_rad!r}, {max_range_ratio!r}; "
                "allowed: values > 0"
            )
        self._predictor = predictor
        self._cos_max = math.cos(max_angle_rad)
        self._ratio = max_range_ratio

    def delete_tracks(self, tracks: Sequence[Track], time_s: float) -> list[Track]:
        """Return the lesser track of every duplicate pair."""
        if len(tracks) < 2:
            return []
        los = []
        for t in tracks:
            a = t.angle_now
            if a is None or a.time_s != time_s:
                a = self._predictor.predict(t.angle, time_s)
            az, el = a.xt[0], a.xt[1]
            ce = math.cos(el)
            r = t.range_now.xt[0] if t.range_now is not None else t.range.xt[0]
            los.append((ce * math.cos(az), ce * math.sin(az), -math.sin(el), r))
        out: dict[int, Track] = {}
        for i in range(len(tracks)):
            for j in range(i + 1, len(tracks)):
                ui, uj = los[i], los[j]
                c = ui[0] * uj[0] + ui[1] * uj[1] + ui[2] * uj[2]
                if c < self._cos_max or abs(ui[3] - uj[3]) > self._ratio * max(ui[3], uj[3]):
                    continue
                a, b = tracks[i], tracks[j]
                rank_a = (a.confirmed, a.n_updates, -a.track_id)
                rank_b = (b.confirmed, b.n_updates, -b.track_id)
                loser = b if rank_a >= rank_b else a
                out[loser.track_id] = loser
        return [t for t in tracks if t.track_id in out]


class CompositeDeleter(Deleter):
    """Deletes a track if any of its deleters would."""

    def __init__(self, deleters: Sequence[Deleter]) -> None:
        if not deleters:
            raise FusionError("deleters: empty; allowed: at least one Deleter")
        self._deleters = tuple(deleters)

    def delete_tracks(self, tracks: Sequence[Track], time_s: float) -> list[Track]:
        """Return the union of the deleters' choices, in the order of ``tracks``."""
        ids: set[int] = set()
        for d in self._deleters:
            for t in d.delete_tracks(tracks, time_s):
                ids.add(t.track_id)
        if not ids:
            return []
        return [t for t in tracks if t.track_id in ids]
