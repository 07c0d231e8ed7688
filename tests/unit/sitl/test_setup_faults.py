"""SITL faults before the first control step, what the CLI prints after a fault, link counters.

Against the test doubles: the fake SITL binary (which SIGKILLs itself on cue), the fake
ArduCopter (which drops or corrupts packets on cue) and a kinematic ownship that faults
mid-run.
"""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from encounters.cli import main
from encounters.core.trajectory_log import read_parquet
from sitl.ardupilot.adapter import AdapterTimeouts, DroneKitAdapter, LinkCounters
from tests.unit.encounters.doubles import KinematicOwnshipDouble

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from fake_autopilot import FakeArduCopter  # noqa: E402

FAKE_BIN = HERE / "fake_sitl_bin.py"


def _fields(out: str) -> dict[str, str]:
    """The CLI summary's lines by their first word."""
    return {line.split(None, 1)[0]: line.split(None, 1)[1] for line in out.splitlines()
            if line.strip() and " " in line.strip()}


def _assert_faulted_before_start(out_dir: Path, stdout: str) -> dict:
    result = json.loads((out_dir / "result.json").read_text())
    assert result["outcome"] == "AUTOPILOT_FAULT"
    assert result["message"].startswith("process_exited: ")
    assert "SITL exited (code -9)" in result["message"]
    assert result["duration_s"] == 0.0  # not one tick flown
    assert result["separation_min_m"] is None  # no sample, not a made-up number
    for name in ("trajectory.parquet", "trajectory.png", "timing.json"):
        assert (out_dir / name).stat().st_size > 0, name
    assert all(len(col) == 0 for col in read_parquet(out_dir / "trajectory.parquet").values())
    lines = _fields(stdout)
    assert lines["outcome"] == "AUTOPILOT_FAULT"
    assert lines["fault"] == result["message"]  # the fault's own words, printed
    assert lines["time"].startswith("0.0 s simulated (of ")
    assert "separation" in lines and "n/a" in lines["separation"]
    timing = json.loads((out_dir / "timing.json").read_text())
    assert timing["simulated_s"] == 0.0
    return timing


@pytest.mark.parametrize(("autopilot", "die_on"), [
    ("ardupilot", "velocity"),  # killed during the run-up to the start point
    ("ardupilot-lockstep", "interval"),  # killed while the link sets up its streams
])
def test_sitl_killed_after_boot_before_the_first_control_step(
        autopilot: str, die_on: str, params_dir: Path, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Once failed with IndexError in plots.py (empty trajectory), rc 1, no result.json."""
    monkeypatch.setenv("FAKE_SITL_DIE", die_on)
    monkeypatch.setenv("FAKE_SITL_SPEEDUP", "10")
    monkeypatch.setenv("FAKE_SITL_ARMABLE_S", "2")
    out_dir = tmp_path / "out"
    rc = main(["run", "E1", "--policy", "nominal", "--autopilot", autopilot,
               "--sitl-bin", str(FAKE_BIN), "--sitl-params", str(params_dir),
               "--instance", "7", "--out", str(out_dir)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err  # the run ended with an outcome, its outputs written
    assert "Traceback" not in captured.err
    timing = _assert_faulted_before_start(out_dir, captured.out)
    link = timing["autopilot_link"]
    assert link["mavlink_packets_received"] > 0  # the link was up before SITL died
    assert link["params_received"] == link["params_expected"] == 40


def test_fault_mid_run_prints_its_message_and_the_time_simulated(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """The summary once printed the card's full duration and no word of the fault."""
    import encounters.core.autopilots as autopilots

    def factory(*_args: object, **_kw: object):
        return lambda card, seeds: KinematicOwnshipDouble(fail_at_tick=600 * 7 + 5)

    monkeypatch.setattr(autopilots, "ownship_factory", factory)
    out_dir = tmp_path / "out"
    assert main(["run", "E1", "--policy", "nominal", "--out", str(out_dir)]) == 0
    lines = _fields(capsys.readouterr().out)
    result = json.loads((out_dir / "result.json").read_text())
    assert result["outcome"] == "AUTOPILOT_FAULT"
    assert lines["fault"] == result["message"] and "link_lost" in result["message"]
    # the physics tick before the failing one: 7 s of a 36 s card
    assert result["duration_s"] == pytest.approx(7.0)
    assert lines["time"].startswith("7.0 s simulated (of ")
    assert json.loads((out_dir / "timing.json").read_text())["simulated_s"] == pytest.approx(7.0)
    assert read_parquet(out_dir / "trajectory.parquet")["t_s"][-1] == pytest.approx(7.0)


def test_a_run_without_fault_prints_no_fault_line(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "out"
    assert main(["run", "E1", "--policy", "nominal", "--out", str(out_dir)]) == 0
    lines = _fields(capsys.readouterr().out)
    assert "fault" not in lines and "planned" not in lines["time"]
    result = json.loads((out_dir / "result.json").read_text())
    assert lines["time"].startswith(f"{result['duration_s']:.1f} s simulated in ")
    assert json.loads((out_dir / "timing.json").read_text())["autopilot_link"] is None


# --------------------------------------------------------------------------- link counters


def _msg(seq: int, src: tuple[int, int] = (1, 1)) -> mavlink.MAVLink_message:
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    mav.seq = seq
    msg = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3)
    return mav.decode(bytearray(msg.pack(mav)))


def test_link_counters_from_sequence_numbers() -> None:
    c = LinkCounters()
    for seq in (250, 251, 254, 255, 1):  # 252, 253 and (wrapping) 0 missing
        c.count(_msg(seq))
    c.count(_msg(7, src=(1, 154)))  # another sender: its own numbering
    c.count(_msg(8, src=(1, 154)))
    c.count(_msg(8, src=(1, 154)))  # the same packet twice
    c.count(mavlink.MAVLink_bad_data(bytearray(b"\xfd\x09"), "invalid MAVLink CRC"))
    c.count(mavlink.MAVLink_bad_data(bytearray(b"Init Gyro*"), "Bad prefix"))  # boot text
    assert c.as_dict() == {"mavlink_packets_received": 8, "mavlink_packets_lost": 3,
                           "mavlink_packets_corrupted": 1, "mavlink_packets_duplicated": 1,
                           "mavlink_noise_runs": 1, "mavlink_sources": 2}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_adapter_counts_packets_dropped_and_corrupted_on_the_link() -> None:
    port = _free_udp_port()
    fake = FakeArduCopter(port, speedup=10.0, armable_after_s=1.0).start()
    adapter = DroneKitAdapter(f"udpin:127.0.0.1:{port}", _site(), timeouts=AdapterTimeouts(
        heartbeat_wall_s=5.0, armable_ap_s=20.0, command_ack_wall_s=1.0, wall_slack_s=5.0))
    try:
        adapter.connect()
        t = adapter.wait_until((adapter.autopilot_time_s or 0.0) + 1.0).t_ap_s
        clean = adapter.link_stats()
        assert clean["mavlink_packets_lost"] == 0 and clean["mavlink_packets_corrupted"] == 0
        assert clean["params_received"] == clean["params_expected"] == 40
        fake.drop_next = 3
        adapter.wait_until(t + 2.0)
        fake.corrupt_next = 1
        adapter.wait_until(t + 4.0)
        deadline = time.monotonic() + 2.0
        while adapter.link_stats()["mavlink_packets_corrupted"] < 1:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        stats = adapter.link_stats()
        # the corrupted packet's number never arrived intact either: it is lost as well
        assert stats["mavlink_packets_lost"] == 4
        assert stats["mavlink_packets_corrupted"] == 1
        assert stats["mavlink_packets_received"] > clean["mavlink_packets_received"]
    finally:
        adapter.close()
        fake.stop()


def _site():
    from aircraft.geodesy import Site

    return Site("Nardo test", 40.5834, -79.8998, 300.0)


def test_parameters_missing_from_the_list_are_fetched_by_index_in_autopilot_time() -> None:
    """ArduCopter streams its list at ~12 parameters per autopilot second: the adapter asks.

    Once, the adapter asked for 10 missing parameters per 0.3 s of wall time after a 0.5 s
    stall, so at speed-up 10 a 20 s download got about 600 of ArduCopter's 1349.
    """
    port = _free_udp_port()
    fake = FakeArduCopter(port, speedup=10.0, armable_after_s=1.0, n_params=600)
    fake.list_limit = 25  # the list stops there; the rest only by index
    fake.start()
    adapter = DroneKitAdapter(f"udpin:127.0.0.1:{port}", _site(), timeouts=AdapterTimeouts(
        heartbeat_wall_s=5.0, params_ap_s=20.0, armable_ap_s=20.0, command_ack_wall_s=1.0,
        wall_slack_s=5.0))
    try:
        adapter.connect()
        assert adapter.params_count == adapter.params_expected == 600
        assert adapter.link_stats()["params_received"] == 600
    finally:
        adapter.close()
        fake.stop()
