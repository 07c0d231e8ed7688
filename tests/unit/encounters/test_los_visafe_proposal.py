"""The `los-visafe` proposal (ViSafe's loss of separation) of the validation model's copy
suas_short_visafe.toml: the same target as suas_short.toml, densities recomputed by hand, bounded
weights, exact probabilities estimated without flying; suas_short.toml's draws pinned."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from encounters.campaign import importance as imp
from encounters.campaign.encounter_model import card_toml, load_model
from encounters.cli import main

DATA = Path(__file__).resolve().parent / "data"
SHORT = DATA / "suas_short.toml"
VISAFE = DATA / "suas_short_visafe.toml"


def test_the_copy_is_the_same_target():
    """Plain draws of both files (same seed) are the same draws with the same target density."""
    a = imp.draw_samples(load_model(SHORT), 200, seed=9)
    b = imp.draw_samples(load_model(VISAFE), 200, seed=9)
    assert [(s.card_id, s.seed, s.draw, s.log_target) for s in a] == \
        [(s.card_id, s.seed, s.draw, s.log_target) for s in b]
    short = load_model(SHORT)
    for s in imp.draw_samples(load_model(VISAFE).with_proposal("los-visafe"), 200, seed=9, proposal=True):
        assert s.log_target == pytest.approx(short.log_density(s.draw), abs=1e-12)


def _truncnorm(x: float, mean: float, std: float, low: float, high: float) -> float:
    return float(stats.truncnorm.pdf(x, (low - mean) / std, (high - mean) / std, loc=mean, scale=std))


def _q_over_p(d: dict) -> float:
    """q / p of one draw from the numbers of the file's [proposals.los-visafe], by hand:
    q = 0.95 prod_i q_i + 0.05 p with q_i = 0.95 c_i + 0.05 p_i for the four variables it
    concentrates (c_i its concentrated density given the platform, p_i the model's)."""
    vtol = d["intruder.platform"] == "vtol"
    own, angle, miss = (float(d[k]) for k in ("ownship.speed_mps", "approach_angle_deg",
                                              "intruder.miss_distance_m"))
    c_over_p = [
        (0.65 if vtol else 0.35) / (0.4 if vtol else 0.6),
        (_truncnorm(own, 10.0, 4.0, 5.0, 10.0) if vtol else 1.0 / 5.0) * 5.0,
        _truncnorm(angle, 0.0, 90.0 if vtol else 45.0, 0.0, 180.0) * 180.0,
        _truncnorm(miss, 0.0, 60.0 if vtol else 25.0, 0.0, 100.0 if vtol else 50.0) * 500.0,
    ]
    return 0.95 * math.prod(0.95 * r + 0.05 for r in c_over_p) + 0.05


def test_draws_log_densities_match_a_recomputation_and_weights_are_bounded():
    samples = imp.draw_samples(load_model(VISAFE).with_proposal("los-visafe"), 3000, seed=31,
                               proposal=True)
    w = np.array([s.weight for s in samples])
    for s in samples[:300]:
        assert s.log_proposal - s.log_target == pytest.approx(math.log(_q_over_p(dict(s.draw))), abs=1e-9)
    assert w.max() <= 1.0 / (1.0 - 0.95) + 1e-9
    assert w.mean() == pytest.approx(1.0, abs=0.08)  # E_q[p / q] = 1: q is normalised
    vtol = np.array([s.draw["intruder.platform"] == "vtol" for s in samples])
    # 0.95 * 0.95 * 0.65 + (1 - 0.95 * 0.95) * 0.4 = 0.6256 of the draws are VTOLs
    assert vtol.mean() == pytest.approx(0.6256, abs=0.03)


def test_each_concentrated_density_integrates_to_one_per_platform():
    model = load_model(VISAFE).with_proposal("los-visafe")
    for name, low, high in (("ownship.speed_mps", 5.0, 10.0), ("approach_angle_deg", 0.0, 180.0),
                            ("intruder.miss_distance_m", 0.0, 500.0)):
        v = model.variable(name)
        x = np.linspace(low, high, 40_001)
        for platform in ("multirotor", "vtol"):
            q = np.exp([v.log_pdf({"intruder.platform": platform, name: t}, proposal=True) for t in x])
            assert np.trapezoid(q, x) == pytest.approx(1.0, abs=2e-3)


def test_exact_probabilities_estimated_without_flying():
    """Events whose target probability is exact (independent uniforms given the platform):
    where the proposal concentrates, the standard error is far below plain Monte Carlo's; a
    region it leaves to the model (miss beyond 100 m) is estimated without bias."""
    samples = imp.draw_samples(load_model(VISAFE).with_proposal("los-visafe"), 4000, seed=32,
                               proposal=True)
    w = np.array([s.weight for s in samples])
    vtol = np.array([s.draw["intruder.platform"] == "vtol" for s in samples])
    miss = np.array([float(s.draw["intruder.miss_distance_m"]) for s in samples])
    angle = np.array([float(s.draw["approach_angle_deg"]) for s in samples])
    cases = (
        (~vtol & (miss < 30.0) & (angle < 30.0), 0.6 * 30.0 / 500 * 30.0 / 180, 10.0),
        (vtol & (miss > 30.0) & (miss < 100.0) & (angle < 135.0), 0.4 * 70.0 / 500 * 135.0 / 180, 5.0),
        (miss > 100.0, 0.8, 0.0),
    )
    for event, exact, gain in cases:
        r = imp.weighted_rate(w, event)
        assert abs(r.estimate - exact) < 3.0 * r.std_error
        if gain:
            assert r.std_error < math.sqrt(exact * (1 - exact) / w.size / gain)


def _cards_sha256(path: Path, name: str | None) -> str:
    """sha256 of the card texts (as `sample` writes them, without the comment header) of draws
    0-19 of seed 4, from the model (name None) or its proposal ``name``."""
    model = load_model(path) if name is None else load_model(path).with_proposal(name)
    samples = imp.draw_samples(model, 20, seed=4, proposal=name is not None)
    text = "".join(card_toml(model.card_mapping(s.draw, s.card_id, s.seed)) for s in samples)
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize(("name", "sha256", "weights"), [
    (None, "c4b14242e921ebfe1c9c00daaa5e5593ac918b7a61d01ad4bf91646ea71a0e88", (1.0, 1.0)),
    ("default", "faa2bb4a9dccb2769a9d4ad4f0ecb6383e7e2f5d0c7174ec9595a54e2206a98d",
     (0.0839014480904999, 0.03863934888687411)),
    ("nmac", "91242cff93b06a3c7e0d8a5905da0671c01a1831fa15b2654521727f4a5d7872",
     (0.07804732887154482, 0.08389321844920543)),
    ("los", "be2e758f9817974b637b7002c0c1aaa0af137792aec9f5627792ecd28aa1305b",
     (0.13940412615750594, 0.14981119405202187)),
])
def test_the_validation_models_draws_are_unchanged(name, sha256, weights):
    """Pinned from the code that drew the README's importance-sampling figures (seed 4 is the
    seed of its `nmac` and `los` runs): the cards of suas_short.toml's draws and two weights."""
    assert _cards_sha256(SHORT, name) == sha256
    if name is not None:
        samples = imp.draw_samples(load_model(SHORT).with_proposal(name), 8, seed=4, proposal=True)
        assert (samples[0].weight, samples[7].weight) == pytest.approx(weights, rel=1e-12)


def test_sample_cli_draws_the_proposal_as_valid_cards(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sample", str(VISAFE), "--n", "6", "--proposal", "los-visafe", "--seed", "5",
                 "--out", str(out)]) == 0
    assert "proposal los-visafe, weighted" in capsys.readouterr().out
    samples = imp.read_samples(out)
    assert len(samples) == 6 and all(s.weight <= 20.0 + 1e-9 for s in samples)
    assert sorted(p.name for p in (out / "cards").iterdir()) == [f"{s.card_id}.toml" for s in samples]


def test_study_importance_pools_sets_as_one_weighted_sample():
    """Pooling several sets' (estimate, standard error, runs) gives the rate of their runs together."""
    from benchmarks.study_importance import pooled

    rng = np.random.default_rng(3)
    w = rng.uniform(0.05, 20.0, 900)
    x = rng.uniform(size=900) < 0.02
    parts = [imp.weighted_rate(w[a:b], x[a:b]).__dict__ for a, b in ((0, 300), (300, 596), (596, 900))]
    whole = imp.weighted_rate(w, x)
    got = pooled(parts)
    assert got["runs"] == 900
    assert got["estimate"] == pytest.approx(whole.estimate, rel=1e-12)
    assert got["std_error"] == pytest.approx(whole.std_error, rel=1e-9)
    assert (got["low"], got["high"]) == pytest.approx((whole.low, whole.high), rel=1e-9)


def test_study_importance_bootstrap_interval_of_runs_saved():
    """Plain Monte Carlo runs (unit weights) save nothing: the interval holds 1x; weighted runs
    with a quarter of the variance save about 4x."""
    from benchmarks.study_importance import bootstrap_runs_saved

    rng = np.random.default_rng(4)
    plain = (rng.uniform(size=2000) < 0.05).astype(float)
    low, high = bootstrap_runs_saved(plain, 0.05, 400)
    assert low < 1.0 < high and high / low < 2.0
    weighted = np.where(rng.uniform(size=2000) < 0.2, 0.25, 0.0)  # mean 0.05, variance 0.0100
    low, high = bootstrap_runs_saved(weighted, 0.05, 400)
    assert low < 0.05 * 0.95 / weighted.var(ddof=1) < high and 3.0 < low and high < 6.0
