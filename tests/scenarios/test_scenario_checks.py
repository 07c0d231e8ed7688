"""The project's CI scenario checks: ``visafe-sim check`` on tests/scenarios/cards/*.toml.

Real closed-loop runs (embedded ownship, truth perception), two per card; each card's
[expect] block is the gate. About 10-20 s on the 2-core machine.
"""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from pathlib import Path

from encounters import checks

CARDS = sorted(str(p) for p in (Path(__file__).parent / "cards").glob("*.toml"))


def test_scenario_cards_pass_their_expect_blocks(tmp_path, capsys):
    assert len(CARDS) >= 3
    parser = argparse.ArgumentParser()
    checks.add_parser(parser.add_subparsers(dest="command"))
    junit = tmp_path / "scenarios.xml"
    args = parser.parse_args(["check", *CARDS, "--junit", str(junit), "--no-progress"])
    rc = checks.cmd_check(args)
    out = capsys.readouterr().out
    assert rc == 0, out
    root = ET.parse(junit).getroot()
    assert root.get("failures") == "0"
    assert len(root.findall("testsuite")) == len(CARDS)
    assert int(root.get("tests")) >= 3 * len(CARDS)
