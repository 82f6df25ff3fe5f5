"""The socket links' spin before block (protocol/wakeup.py SpinWait, Link.spin_s; issue 12).

On a real UDP pair (and a TCP pair): an answer that arrives while the wait spins is returned
without a blocking select; one that comes after the budget still arrives within the timeout; a
signal ends the spin at once; a wait with timeout 0, a wait after no send, and budget 0 never
spin; repeated waits past the budget stop the spinning for a pause that doubles, and an answer
within the budget ends it."""
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from protocol import wakeup
from protocol.links import open_link
from protocol.wakeup import SpinWait
from sitl.processes import free_port

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def udp():
    """(listening end, sending end): the sending end has sent, so its first wait is armed."""
    a = open_link("udpin:127.0.0.1:0")
    b = open_link(f"udpout:127.0.0.1:{a.local_address[1]}")
    b.send(b"hello")
    assert a.recv_chunks(1.0) == [b"hello"]
    yield a, b
    a.close()
    b.close()


def send_later(link, data: bytes, after_s: float) -> threading.Thread:
    t = threading.Thread(target=lambda: (time.sleep(after_s), link.send(data)))
    t.start()
    return t


@pytest.fixture
def no_select(monkeypatch):
    """The blocking waits (timeout > 0) that fell back to wait_readable."""
    calls = []
    real = wakeup.wait_readable

    def wait_readable(fds, timeout_s):
        if timeout_s > 0.0:
            calls.append(timeout_s)
        return real(fds, timeout_s)

    monkeypatch.setattr(wakeup, "wait_readable", wait_readable)
    return calls


def test_an_answer_during_the_spin_is_returned_without_blocking(udp, no_select):
    a, b = udp
    b.spin_s = 1.0                             # far longer than the answer takes
    t = send_later(a, b"answer", 0.02)
    t0 = time.monotonic()
    got = b.recv_chunks(2.0)
    took = time.monotonic() - t0
    t.join()
    assert got == [b"answer"] and took < 0.5
    assert no_select == [] and b.spin_counts == {"spins": 1, "hits": 1, "backoffs": 0}


def test_an_answer_after_the_budget_still_arrives_within_the_timeout(udp):
    a, b = udp
    b.spin_s = 0.005
    t = send_later(a, b"late", 0.2)
    t0 = time.monotonic()
    got = b.recv_chunks(2.0)
    took = time.monotonic() - t0
    t.join()
    assert got == [b"late"] and 0.15 < took < 1.5
    assert b.spin_counts == {"spins": 1, "hits": 0, "backoffs": 0}


def test_a_tcp_answer_during_the_spin_is_returned_without_blocking(no_select):
    port = free_port()
    server = open_link(f"tcpin:127.0.0.1:{port}")
    client = open_link(f"tcp:127.0.0.1:{port}")
    try:
        assert client.send(b"hello")
        deadline = time.monotonic() + 2.0
        got = []
        while not got and time.monotonic() < deadline:
            got = server.recv_chunks(0.0)         # polls: never spins, never blocks
            time.sleep(0.001)
        assert got == [b"hello"] and server.spin_counts["spins"] == 0
        client.spin_s = 1.0
        t = send_later(server, b"answer", 0.02)
        got = client.recv_chunks(2.0)
        t.join()
        assert got == [b"answer"] and no_select == [] and client.spin_counts["hits"] == 1
    finally:
        client.close()
        server.close()


def test_no_spin_with_timeout_zero_without_a_send_or_with_budget_zero(udp, monkeypatch):
    a, b = udp
    b.spin_s = 0.05
    t0 = time.perf_counter()
    assert b.recv_chunks(0.0) == []                    # a poll: returns at once ...
    assert time.perf_counter() - t0 < 0.02 and b.spin_counts["spins"] == 0
    assert b.recv_chunks(0.01) == [] and b.spin_counts["spins"] == 1   # ... and leaves the send's wait armed
    assert b.recv_chunks(0.01) == [] and b.spin_counts["spins"] == 1   # no send since: blocks at once
    calls = []
    real = wakeup.wait_readable
    monkeypatch.setattr(wakeup, "wait_readable", lambda fds, timeout_s: calls.append(timeout_s) or real(fds, timeout_s))
    b.spin_s = 0.0                                     # block at once: wait_readable with the whole timeout
    b.send(b"x")
    assert b.recv_chunks(0.01) == [] and calls == [0.01] and b.spin_counts["spins"] == 1


def test_repeated_waits_past_the_budget_back_off_and_an_answer_ends_the_back_off(udp):
    a, b = udp
    b.spin_s = 0.001
    sp = b._spin
    pause = sp.PAUSE_FIRST_S = sp._pause_s = 0.05    # longer than the paused waits below, even loaded

    def wait_unanswered():
        b.send(b"x")
        assert b.recv_chunks(0.003) == []
        assert a.recv_chunks(0.0)                      # (drain the listener)

    for _ in range(SpinWait.MISSES):
        wait_unanswered()
    assert b.spin_counts == {"spins": SpinWait.MISSES, "hits": 0, "backoffs": 1}
    for _ in range(3):                                 # paused: these block at once
        wait_unanswered()
    assert b.spin_counts["spins"] == SpinWait.MISSES
    time.sleep(pause)
    wait_unanswered()                                  # one try after the pause; its miss pauses twice as long
    assert b.spin_counts == {"spins": SpinWait.MISSES + 1, "hits": 0, "backoffs": 2}
    assert sp._pause_s == 4 * pause
    time.sleep(2 * pause)
    b.send(b"x")
    a.recv_chunks(0.5)
    a.send(b"answer")                                  # there before the wait: a hit
    assert b.recv_chunks(0.5) == [b"answer"]
    assert b.spin_counts == {"spins": SpinWait.MISSES + 2, "hits": 1, "backoffs": 2}
    for _ in range(SpinWait.MISSES - 1):               # the back-off starts over: MISSES misses again
        wait_unanswered()
    assert b.spin_counts["backoffs"] == 2
    wait_unanswered()
    assert b.spin_counts["backoffs"] == 3 and sp._pause_s == 2 * pause


def test_the_pause_is_bounded():
    sp = SpinWait(0.001)
    for _ in range(40):
        sp._miss(time.perf_counter())
    assert sp._pause_s == SpinWait.PAUSE_MAX_S


def test_a_signal_ends_the_spin_at_once():
    code = textwrap.dedent("""
        import os, signal, threading, time
        from protocol.links import open_link
        from protocol.wakeup import install_signal_wakeup, signal_count
        install_signal_wakeup()
        signal.signal(signal.SIGUSR1, lambda s, f: None)
        a = open_link("udpin:127.0.0.1:0")
        b = open_link(f"udpout:127.0.0.1:{a.local_address[1]}")
        b.spin_s = 3.0                              # the spin alone would outlast the test
        b.send(b"x")
        threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGUSR1)).start()
        t0 = time.monotonic(); got = b.recv(5.0); dt = time.monotonic() - t0
        print(got, 0.15 < dt < 1.0, signal_count(), b.spin_counts)
    """)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=20)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[] True 1 {'spins': 1, 'hits': 0, 'backoffs': 0}"


def test_a_closed_socket_never_spins_or_hangs():
    a = open_link("udpin:127.0.0.1:0")
    a.spin_s = 1.0
    a._spin.arm()
    a._sock.close()                                    # underneath the link
    t0 = time.monotonic()
    assert a.recv_chunks(0.05) == [] and time.monotonic() - t0 < 0.5
    assert a.spin_counts["spins"] == 0
