"""The project's CI scenario checks: ``visafe-sim check`` on tests/scenarios/cards/*.toml.

Real closed-loop runs (embedded ownship, truth perception), two per card (six for the head-on
card, whose P(NMAC) criterion needs them to be decided); each card's [expect] block is the
gate, and every criterion must come out PASS: an inconclusive one fails the test.
"""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from pathlib import Path

from encounters.cli import check as check_cmd

CARDS = sorted(str(p) for p in (Path(__file__).parent / "cards").glob("*.toml"))


def test_scenario_cards_pass_their_expect_blocks(tmp_path, capsys):
    assert len(CARDS) >= 3
    parser = argparse.ArgumentParser()
    check_cmd.add_parser(parser.add_subparsers(dest="command"))
    junit = tmp_path / "scenarios.xml"
    args = parser.parse_args(["check", *CARDS, "--junit", str(junit), "--no-progress"])
    rc = check_cmd.cmd_check(args)
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "verdict: PASS" in out and "INCONCLUSIVE" not in out
    root = ET.parse(junit).getroot()
    assert root.get("failures") == "0"
    p_nmac = root.findall(".//testcase[@name='p_nmac_max: P(NMAC) <= 0.5']")
    assert len(p_nmac) == 1 and "upper bound <= 0.5" in p_nmac[0].find("system-out").text
    assert len(root.findall("testsuite")) == len(CARDS)
    assert int(root.get("tests")) >= 3 * len(CARDS)
