import numpy as np
import pytest

from visafe.detection.errors import DetectionError
from visafe.detection.tracker import ImageTracker, TrackerConfig


def _one(c, p, wh=(6.0, 4.0)):
    return (np.array([c], float), np.array([p], float), np.array([wh]), np.array([0.9]),
            np.array([250.0]))


def test_track_offset_associates_and_confirms():
    trk = ImageTracker(TrackerConfig(gate_px=5.0, min_hits=2))
    a = trk.update(*_one((100, 100), (98, 100)))
    assert len(a) == 1 and not a[0].confirmed
    # The intruder moved 20 px right; its predicted previous position is the old centre.
    b = trk.update(*_one((120, 100), (101, 100)))
    assert b[0].track_id == a[0].track_id and b[0].confirmed and b[0].hits == 2


def test_detection_whose_offset_points_elsewhere_starts_a_new_track():
    trk = ImageTracker(TrackerConfig(gate_px=5.0, motion_gate_px=0.0))
    a = trk.update(*_one((100, 100), (100, 100)))
    # Same place as before, but the offset says it came from 30 px away: not the same target.
    b = trk.update(*_one((100, 100), (130, 100)))
    assert b[0].track_id != a[0].track_id and not b[0].confirmed
    assert trk.n_tracks == 2


def test_alignment_moves_the_old_track_into_the_current_frame():
    trk = ImageTracker(TrackerConfig(gate_px=4.0, motion_gate_px=0.0))
    a = trk.update(*_one((100, 100), (100, 100)))
    H = np.array([[1.0, 0.0, -40.0], [0.0, 1.0, 10.0], [0.0, 0.0, 1.0]])  # the ownship turned
    b = trk.update(*_one((61, 110), (60, 110)), H_prev_to_cur=H)
    assert b[0].track_id == a[0].track_id
    # Without the alignment the same detection is 40 px off: a new track.
    c = ImageTracker(TrackerConfig(gate_px=4.0, motion_gate_px=0.0))
    first = c.update(*_one((100, 100), (100, 100)))[0]
    assert c.update(*_one((61, 110), (60, 110)))[0].track_id != first.track_id


def test_tracks_are_deleted_after_max_missed_frames():
    trk = ImageTracker(TrackerConfig(max_missed=1))
    trk.update(*_one((50, 50), (50, 50)))
    empty = (np.zeros((0, 2)),) * 3 + (np.zeros(0), np.zeros(0))
    trk.update(*empty)
    assert trk.n_tracks == 1
    trk.update(*empty)
    assert trk.n_tracks == 0


def test_mismatched_lengths_raise():
    with pytest.raises(DetectionError, match="same length"):
        ImageTracker().update(np.zeros((2, 2)), np.zeros((1, 2)), np.zeros((2, 2)),
                              np.zeros(2), np.zeros(2))


def test_motion_gate_rescues_a_poor_offset_prediction():
    trk = ImageTracker(TrackerConfig(gate_px=5.0, motion_gate_px=30.0))
    a = trk.update(*_one((100, 100), (100, 100)))
    b = trk.update(*_one((120, 100), (140, 100)))  # offset wrong by 40 px, target moved 20 px
    assert b[0].track_id == a[0].track_id and b[0].confirmed
    far = trk.update(*_one((300, 300), (300, 300)))
    assert far[0].track_id != a[0].track_id


@pytest.mark.parametrize("predict", [True, False])
def test_near_fast_crosser_keeps_one_track_only_with_the_image_velocity(predict):
    # A near target crossing 50 -> 80 px per frame; the offset head sees no motion (its
    # predicted previous centre is the current one), so only the motion gate can pair it.
    cfg = TrackerConfig(gate_px=12.0, gate_box_factor=0.5, motion_gate_px=40.0,
                        predict_velocity=predict)
    trk = ImageTracker(cfg)
    u, ids = 100.0, []
    for step in (0.0, 50.0, 56.0, 62.0, 68.0, 74.0, 80.0):
        u += step
        ids.append(trk.update(*_one((u, 300), (u, 300), wh=(30.0, 12.0)))[0].track_id)
    if predict:
        assert len(set(ids)) == 1
    else:
        assert len(set(ids)) > 1  # 62 px > 40 + 0.5 * 30: the track breaks
