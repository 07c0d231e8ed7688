"""The MIT LL Bayesian-network reader and sampler, against properties the tables fix.

The parameter files are not part of the project: they are read from
``../shared/reference/mitll-encounter-models/`` (relative to the repository) and the tests
skip when that folder is absent.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from encounters.campaign.mitll import (
    FT_TO_M,
    KT_TO_MPS,
    PLATFORM_SPEEDS_MPS,
    is_mitll_file,
    load_paired_model,
    marginal,
    read_bayes_net,
)
from encounters.core.errors import CardError

ROOT = Path(__file__).resolve().parents[3]
MODELS = ROOT.parent / "shared" / "reference" / "mitll-encounter-models"
FWSE = MODELS / "uncor_1200only_fwse_v1p2.txt"
FILES = ("uncor_1200only_fwse_v1p2.txt", "uncor_1200only_rotorcraft_v1p2.txt", "uncor_1200code_v2p1.txt")

pytestmark = pytest.mark.skipif(not FWSE.is_file(), reason=f"MIT LL parameter files not found in {MODELS}")


@pytest.fixture(scope="module")
def fwse():
    return read_bayes_net(FWSE)


@pytest.mark.parametrize("name", FILES)
def test_tables_are_conditional_distributions(name):
    net = read_bayes_net(MODELS / name)
    assert is_mitll_file(MODELS / name)
    for network in (net.initial, net.transition):
        for i, counts in enumerate(network.counts):
            if counts is None:
                continue
            q = int(np.prod(network.bins[network.parents(i)]))
            assert counts.shape == (network.bins[i], q)
            p = network.probabilities(i)
            assert np.allclose(p.sum(axis=0), 1.0) and np.all(p >= 0)
    assert [lb for lb in net.transition.labels if lb.endswith("(t+1)")] == \
        ["\\dot v(t+1)", "\\dot h(t+1)", "\\dot \\psi(t+1)"]


def test_sampled_marginals_match_the_tables(fwse):
    rng = np.random.default_rng(20250)
    n = 40_000
    x = fwse.sample_initial(n, rng)
    for i, label in enumerate(fwse.initial.labels):
        exact = marginal(fwse.initial, i)
        assert exact.sum() == pytest.approx(1.0)
        freq = np.bincount(x[:, i], minlength=exact.size) / n
        sigma = np.sqrt(exact * (1 - exact) / n)
        assert np.all(np.abs(freq - exact) <= 5 * sigma + 1e-12), label


def test_transition_step_matches_its_table(fwse):
    """One step of h-dot from a fixed initial state follows the transition table's column."""
    rng = np.random.default_rng(7)
    x0 = fwse.sample_initial(1, rng)[0]
    t = fwse.transition
    i = t.labels.index("\\dot h(t+1)")
    state = np.zeros((1, len(t.labels)), dtype=int)
    state[0, :len(x0)] = x0
    for j in t.order:  # parents among the t+1 variables first
        if t.counts[j] is not None and j != i:
            state[0, j] = t.draw(j, state, rng)[0]
    column = t.probabilities(i)[:, t.column(i, state)[0]]
    draws = t.draw(i, np.repeat(state, 20_000, axis=0), rng)
    freq = np.bincount(draws, minlength=column.size) / draws.size
    assert np.all(np.abs(freq - column) <= 5 * np.sqrt(column * (1 - column) / draws.size) + 1e-12)


def test_track_values_stay_in_their_bins(fwse):
    rng = np.random.default_rng(3)
    for bins in fwse.sample_initial(20, rng):
        track = fwse.track(bins, 30, rng)
        assert track["t_s"].shape == (31,)
        for name, label in (("vdot_kt_s", "\\dot v"), ("hdot_ft_min", "\\dot h"),
                            ("psidot_deg_s", "\\dot \\psi")):
            edges = fwse.boundaries[fwse.index(label)]
            assert np.all((track[name] >= edges[0]) & (track[name] <= edges[-1]))
        # altitude integrates the vertical rate (ft/min over 1 s steps)
        assert np.allclose(np.diff(track["altitude_ft"]), track["hdot_ft_min"][:-1] / 60.0)


def test_paired_cards_fly_inside_the_platform_envelope():
    model = load_paired_model(FWSE, "crewed_fixed_wing", "c172")
    lo, hi = PLATFORM_SPEEDS_MPS["c172"]
    for s in model.draw_samples(6, seed=1):
        data = model.card_mapping(s.draw, s.card_id, s.seed)
        assert data["intruder"]["platform"] == "c172"
        assert lo <= data["intruder"]["speed_mps"] <= hi
        own = data["ownship"]["altitude_m"]
        assert 60.0 <= own <= 120.0
        dz = data["intruder"]["vertical_offset_m"] * (1 if data["intruder"]["horizon"] == "above" else -1)
        # the cards carry 3 decimals (each value rounded by at most 0.5 mm or 0.5 mm/s)
        assert own + dz == pytest.approx(s.draw["mitll.altitude_ft"] * FT_TO_M, abs=1.1e-3)
        assert s.track["airspeed_kt"][0] * KT_TO_MPS == pytest.approx(data["intruder"]["speed_mps"],
                                                                     abs=5.1e-4)
        assert s.tries >= 1 and math.isfinite(s.track["altitude_ft"][-1])


def test_malformed_file_is_refused_by_section(tmp_path):
    lines = FWSE.read_text().splitlines()
    at = lines.index("# N_initial") + 1
    lines[at] = " ".join(lines[at].split()[:-3])
    bad = tmp_path / "bad.txt"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(CardError) as err:
        read_bayes_net(bad)
    assert err.value.key == "N_initial" and "bad.txt" in str(err.value)


def test_weighted_draws_keep_the_network_as_target_and_self_normalise(tmp_path, capsys):
    """With the pairing drawn from its proposal: raw weights p / q of the pairing's values,
    normalised to mean 1 (acceptance depends on the drawn vertical miss); the intruder and the
    acceptance rule are the network's as before."""
    model = load_paired_model(FWSE, "crewed_fixed_wing", "c172")
    plain = model.draw_samples(5, seed=4)
    weighted = model.draw_samples(5, seed=4, proposal=True)
    assert all(s.weight == 1.0 for s in plain)
    w = np.array([s.weight for s in weighted])
    assert w.mean() == pytest.approx(1.0, abs=1e-12) and w.std() > 0.05
    raw = np.exp([s.log_target for s in weighted])
    assert w == pytest.approx(raw / raw.mean())
    lo, hi = PLATFORM_SPEEDS_MPS["c172"]
    assert all(lo <= s.draw["intruder.speed_mps"] <= hi for s in weighted)
    assert weighted[0].draw != plain[0].draw  # the pairing is drawn from another density
    from encounters.cli import main

    out = tmp_path / "s"
    assert main(["sample", str(FWSE), "--n", "2", "--seed", "4", "--proposal", "--out", str(out)]) == 0
    assert "proposal, weighted" in capsys.readouterr().out
    rows = (out / "samples.csv").read_text().splitlines()[1:]
    assert sum(float(r.rsplit(",", 1)[1]) for r in rows) == pytest.approx(2.0)


def test_rotorcraft_tracks_say_which_platform_flies_them(tmp_path, capsys):
    from encounters.cli import main

    rotor = MODELS / "uncor_1200only_rotorcraft_v1p2.txt"
    assert main(["sample", str(rotor), "--n", "1", "--seed", "1", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "rotorcraft tracks are flown by the 'c172' card platform" in out
    assert main(["sample", str(FWSE), "--n", "1", "--seed", "1", "--out", str(tmp_path / "f")]) == 0
    assert "rotorcraft tracks are flown" not in capsys.readouterr().out
