"""The netns MAVLink bridge (pty <-> loopback UDP) carries every byte, unchanged, under load."""

from __future__ import annotations

import os
import select
import socket
import termios
import threading
import time

import numpy as np

from sitl.ardupilot.process import _PtyRelay, is_raw, make_raw

SPECIAL = bytes([0x03, 0x04, 0x0A, 0x0D, 0x11, 0x13, 0x1A, 0x1C, 0x7F, 0xFF, 0x00])
"""Bytes a cooked tty changes or eats: ^C ^D LF CR XON XOFF ^Z ^\\ DEL, 0xff (PARMRK), NUL."""


def _payload(n: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    data = bytearray(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
    data[:256] = bytes(range(256))  # every value, in order, at the start
    for i in range(0, n - len(SPECIAL), 4099):  # and runs of the dangerous ones throughout
        data[i:i + len(SPECIAL)] = SPECIAL
    return bytes(data)


def test_a_fresh_pty_is_cooked_and_make_raw_fixes_it() -> None:
    master, slave = os.openpty()
    try:
        assert not is_raw(slave)  # ICRNL, IXON, OPOST, ECHO, ICANON, ISIG by default
        make_raw(slave)
        assert is_raw(slave)
        iflag = termios.tcgetattr(slave)[0]
        assert not iflag & (termios.IXOFF | termios.INLCR | termios.IGNCR)
    finally:
        os.close(master)
        os.close(slave)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        select.select([], [fd], [], 1.0)
        try:
            n = os.write(fd, view[:8192])
        except BlockingIOError:
            continue
        view = view[n:]


def test_relay_carries_megabytes_both_ways_unchanged_with_slow_readers() -> None:
    """3 MB autopilot -> adapter and 2 MB adapter -> autopilot at once, through the real relay.

    The autopilot end (the pty slave, raw as SitlProcess leaves it) reads in pauses, so the pty
    fills and the relay meets EAGAIN and partial writes; the adapter end sends datagrams of
    random sizes (1 byte to 8 KiB) and reads the relay's datagrams as a stream. Every byte
    must arrive, in order, in each direction, and the relay must count no drop.
    """
    out_data = _payload(3_000_000, 1)  # autopilot -> adapter
    in_data = _payload(2_000_000, 2)  # adapter -> autopilot
    master, slave = os.openpty()
    make_raw(slave)
    os.set_blocking(slave, False)
    adapter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    adapter.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
    adapter.bind(("127.0.0.1", 0))
    relay = _PtyRelay(master, adapter.getsockname()[1])
    adapter.connect(("127.0.0.1", relay.local_port))
    got_out = bytearray()
    got_in = bytearray()
    errors: list[BaseException] = []
    stop = threading.Event()

    def autopilot_writes() -> None:
        try:
            _write_all(slave, out_data)
        except BaseException as err:  # reported below
            errors.append(err)

    def autopilot_reads() -> None:
        rng = np.random.default_rng(3)
        try:
            while len(got_in) < len(in_data) and not stop.is_set():
                select.select([slave], [], [], 0.2)
                try:
                    got_in.extend(os.read(slave, int(rng.integers(1, 4096))))
                except BlockingIOError:
                    continue
                if rng.random() < 0.01:
                    time.sleep(0.02)  # a busy autopilot: the pty fills up behind it
        except BaseException as err:
            errors.append(err)

    def adapter_sends() -> None:
        rng = np.random.default_rng(4)
        sent = 0
        try:
            while sent < len(in_data) and not stop.is_set():
                if sent - len(got_in) > 200_000:  # a sane sender: bounded data in flight
                    time.sleep(0.001)
                    continue
                n = int(rng.integers(1, 8192))
                adapter.send(in_data[sent:sent + n])
                sent += len(in_data[sent:sent + n])
        except BaseException as err:
            errors.append(err)

    def adapter_reads() -> None:
        adapter.settimeout(0.2)
        try:
            while len(got_out) < len(out_data) and not stop.is_set():
                try:
                    got_out.extend(adapter.recv(65536))
                except TimeoutError:
                    continue
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=f, daemon=True)
               for f in (autopilot_reads, adapter_reads, autopilot_writes, adapter_sends)]
    try:
        for t in threads:
            t.start()
        progress, last_progress = (0, 0), time.monotonic()
        while (len(got_out) < len(out_data) or len(got_in) < len(in_data)) and not errors:
            now = (len(got_out), len(got_in))
            if now != progress:
                progress, last_progress = now, time.monotonic()
            # bytes lost on the way leave a reader waiting for ever: 5 s without progress
            assert time.monotonic() - last_progress < 5.0, (
                f"stalled: {now[0]}/{len(out_data)} out, {now[1]}/{len(in_data)} in, "
                f"{relay.stats()}")
            time.sleep(0.05)
        assert not errors, errors
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=5)
        relay.close()
        adapter.close()
        for fd in (master, slave):
            os.close(fd)
    assert len(got_out) == len(out_data) and bytes(got_out) == out_data
    assert len(got_in) == len(in_data) and bytes(got_in) == in_data
    stats = relay.stats()
    assert stats["relay_bytes_dropped"] == 0
    assert stats["relay_bytes_out"] == len(out_data) and stats["relay_bytes_in"] == len(in_data)
    # a burst goes in large datagrams, not one per read
    assert stats["relay_datagrams_out"] < len(out_data) / 1000


def _taken(relay: _PtyRelay) -> int:
    """Bytes the relay has written to the pty or holds for it."""
    with relay._pty_lock:
        return relay.bytes_in + len(relay._to_pty)


def test_direct_writes_keep_order_with_relayed_bytes_through_a_full_pty() -> None:
    """write_direct (the lockstep's deliveries, from the caller's thread) and relayed datagrams
    reach the autopilot in the order they were handed over, nothing lost, also while the pty
    is full (the autopilot not reading: what the pty does not take is queued for the relay's
    thread, and later direct writes queue behind it)."""
    master, slave = os.openpty()
    make_raw(slave)
    adapter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    adapter.bind(("127.0.0.1", 0))
    relay = _PtyRelay(master, adapter.getsockname()[1])
    adapter.connect(("127.0.0.1", relay.local_port))
    try:
        data = _payload(600_000, 5)
        chunks = [data[i:i + 1500] for i in range(0, len(data), 1500)]
        sent = bytearray()
        for k, chunk in enumerate(chunks):
            if k % 50 == 7:  # now and then a datagram, once the relay has taken it
                want = _taken(relay) + len(chunk)
                adapter.send(chunk)
                deadline = time.monotonic() + 5.0
                while _taken(relay) < want and time.monotonic() < deadline:
                    time.sleep(0.001)
                assert _taken(relay) == want
            else:
                relay.write_direct(chunk)
            sent += chunk
        assert relay._to_pty  # the pty filled up: some bytes wait for the relay's thread
        got = bytearray()
        deadline = time.monotonic() + 20.0
        while len(got) < len(sent) and time.monotonic() < deadline:
            if select.select([slave], [], [], 0.5)[0]:
                got += os.read(slave, 65536)
        assert bytes(got) == bytes(sent)
        stats = relay.stats()
        assert stats["relay_bytes_in"] == len(sent) and stats["relay_bytes_dropped"] == 0
    finally:
        relay.close()
        adapter.close()
        for fd in (master, slave):
            os.close(fd)


def test_a_direct_write_never_overtakes_bytes_the_relay_still_holds() -> None:
    """With bytes still queued for the pty (the relay's thread not yet at them), a direct write
    queues behind them even though the pty has room: the autopilot reads both in order."""
    master, slave = os.openpty()
    make_raw(slave)
    relay = _PtyRelay(master, 9)  # the UDP side is not used here
    try:
        relay._stop.set()
        relay._thread.join(timeout=5)  # the relay's thread stopped: nothing flushes the queue
        with relay._pty_lock:
            relay._to_pty += b"relayed;"
        relay.write_direct(b"direct;")
        assert not select.select([slave], [], [], 0.05)[0]  # nothing written ahead of the queue
        assert relay._write_master()
        time.sleep(0.05)
        assert os.read(slave, 100) == b"relayed;direct;"
        assert relay.bytes_in == len(b"relayed;direct;")
        relay.write_direct(b"now")  # an empty queue: written at once
        assert select.select([slave], [], [], 1.0)[0] and os.read(slave, 100) == b"now"
    finally:
        relay._sock.close()
        for fd in (master, slave):
            os.close(fd)
