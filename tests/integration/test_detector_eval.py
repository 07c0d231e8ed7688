import json

import pytest

from encounters.core.perception.surrogate import load_surrogate_model
from encounters.training.evaluation import evaluate
from encounters.training.scoring import EvalConfig

pytestmark = [pytest.mark.slow, pytest.mark.render]


def test_eval_writes_tables_and_a_loadable_surrogate_calibration(tmp_path):
    cfg = EvalConfig(weather=("clear_noon",), sequences_per_preset=3, frames_per_sequence=5,
                     clear_factor=1,
                     seed=4242)
    cal = tmp_path / "cal.json"
    res = evaluate(cfg, tmp_path, calibration=cal, log=lambda s: None)
    doc = json.loads(res.json_path.read_text())
    assert doc["summary"]["overall"]["frames"] == 3 * 4  # first frame of a sequence: no pair
    assert "| clear_noon" in res.markdown_path.read_text()
    model = load_surrogate_model(cal)
    assert model.source.startswith("fit to")
    assert 0.0 < model.probability_of_track(50.0, True, "clear_noon") <= 1.0
    assert set(model.weather_names) >= {"clear_noon", "haze"}
