"""The rendered closed loop on a shortened E1: renderer, detector, fusion, CBF, video."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.render]


def test_short_rendered_e1_gates_cameras_and_writes_the_video(tmp_path: Path) -> None:
    import cv2

    from encounters.core.cards import load_card
    from encounters.core.loop import run_encounter
    from encounters.core.outputs import write_run_outputs

    card = load_card("E1", ["perception.mode=rendered", "intruder.time_to_cpa_s=6",
                            "thresholds.run_after_cpa_s=3"])
    # Keep the short time to CPA (the card draws it from 24-28 s): about 9 s simulated.
    card = dataclasses.replace(
        card, randomise=tuple((k, d) for k, d in card.randomise if k != "intruder.time_to_cpa_s"))
    run = run_encounter(card, policy="visafe", run_index=0, seed=1)
    pipeline = run.perception
    cost = pipeline.cost
    n_frames = len({r.time_s for r in pipeline.recorded})
    assert cost.frames_rendered + cost.frames_skipped == 2 * n_frames
    assert cost.frames_rendered > 0
    assert cost.frames_skipped > 0  # after the CPA the intruder leaves both cameras
    # The intruder was detected and fused into a confirmed track.
    assert any(r.rendered and r.tracks for r in pipeline.recorded)
    assert any(est for _, est in pipeline.estimates_log)
    # Unrendered frames keep the video's layout: every time has both cameras' tiles.
    assert all(r.image.shape == pipeline.recorded[0].image.shape for r in pipeline.recorded)
    files = write_run_outputs(run, tmp_path / "out")
    video = next(p for p in files.values() if p.suffix == ".mp4")
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n_frames
    cap.release()
