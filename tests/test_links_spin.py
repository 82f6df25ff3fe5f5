"""The socket links' spin before block (protocol/wakeup.py SpinWait, Link.spin_s; issue 12).

On a real UDP pair (and a TCP pair): an answer that arrives while the wait spins is returned
without a blocking select; one that comes after the budget still arrives within the timeout; a
signal ends the spin at once; a wait with timeout 0, a wait after no send, and budget 0 never
spin; repeated waits past the budget stop the spinning for a pause that doubles, and an answer
within the budget ends it."""
import os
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


@pytest.fixture
def core_kept(monkeypatch):
    """The spins never lose their core (on a loaded machine one can: that backs off at once, and
    the exact counts below would not hold)."""
    monkeypatch.setattr(time, "thread_time", time.perf_counter)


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


def test_an_answer_during_the_spin_is_returned_without_blocking(udp, no_select, core_kept):
    a, b = udp
    b.spin_s = 1.0                             # far longer than the answer takes
    t = send_later(a, b"answer", 0.02)
    t0 = time.monotonic()
    got = b.recv_chunks(2.0)
    took = time.monotonic() - t0
    t.join()
    assert got == [b"answer"] and took < 0.5
    assert no_select == [] and b.spin_counts == {"spins": 1, "hits": 1, "backoffs": 0}


def test_an_answer_after_the_budget_still_arrives_within_the_timeout(udp, core_kept):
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


def test_repeated_waits_past_the_budget_back_off_and_an_answer_ends_the_back_off(udp, core_kept):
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
    b.spin_s = 0.5
    t = send_later(a, b"answer", 0.01)                # an answer that comes during the spin ...
    assert b.recv_chunks(1.0) == [b"answer"]
    t.join()
    b.spin_s = 0.001
    assert b.spin_counts == {"spins": SpinWait.MISSES + 2, "hits": 1, "backoffs": 2}   # ... ends the back-off
    b.send(b"x")
    a.recv_chunks(0.5)
    a.send(b"there")                                   # one there before the wait tells nothing
    assert b.recv_chunks(0.5) == [b"there"]
    assert b.spin_counts["hits"] == 2 and sp._misses == 0
    for _ in range(SpinWait.MISSES - 1):               # the back-off starts over: MISSES misses again
        wait_unanswered()
    assert b.spin_counts["backoffs"] == 2
    wait_unanswered()
    assert b.spin_counts["backoffs"] == 3 and sp._pause_s == 2 * pause


def test_the_pause_is_bounded():
    sp = SpinWait(0.001)
    for _ in range(40):
        sp._judge(0.001, 0.001, answered=False)
    assert sp.backoffs == 40 - SpinWait.MISSES + 1 and sp._pause_s == SpinWait.PAUSE_MAX_S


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


def test_a_spin_that_lost_its_core_backs_off_at_once():
    """More than half the budget spent off the CPU (sched_yield gave the core to a process that
    kept it for its time slice): more runnable processes than cores, so the spin backs off at
    once, answered or not. A short stall (a vCPU waking from idle) is not that."""
    sp = SpinWait(0.001)
    for _ in range(3 * SpinWait.MISSES):
        sp._judge(200e-6, 100e-6, answered=True)
    assert sp.backoffs == 0
    sp._judge(0.003, 0.0002, answered=True)
    assert sp.backoffs == 1
    sp._resume_at = 0.0
    sp._judge(0.002, 0.0002, answered=False)           # the try after the pause
    assert sp.backoffs == 2 and sp._pause_s == 4 * SpinWait.PAUSE_FIRST_S


PINNED_ECHO = """
import os, sys
os.sched_setaffinity(0, {int(sys.argv[2])})
from protocol.links import open_link
link = open_link(f"udpin:127.0.0.1:{sys.argv[1]}")
link.spin_s = float(sys.argv[4])
print("ready", flush=True)
for _ in range(int(sys.argv[3])):
    got = []
    while not got:
        got = link.recv_chunks(1.0)
    link.send(got[-1])
print(link.spin_counts["backoffs"], flush=True)
"""

BUSY = "import os, sys\nos.sched_setaffinity(0, {int(sys.argv[1])})\nwhile True: pass"


def _pinned_lockstep(spin_s: float, busy: bool, n: int = 400) -> tuple[float, int, int]:
    """n exchanges between two spinning ends pinned to one core (with a busy loop there, if
    busy): (mean exchange in s, back-offs of this end, of the echo)."""
    from sitl.processes import free_udp_port

    core = min(os.sched_getaffinity(0))
    port = free_udp_port()
    hog = subprocess.Popen([sys.executable, "-c", BUSY, str(core)]) if busy else None
    echo = subprocess.Popen([sys.executable, "-c", PINNED_ECHO, str(port), str(core), str(n), str(spin_s)],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    mask = os.sched_getaffinity(0)
    try:
        assert echo.stdout.readline().strip() == "ready"
        os.sched_setaffinity(0, {core})
        link = open_link(f"udpout:127.0.0.1:{port}")
        link.spin_s = spin_s
        t0 = time.monotonic()
        for _ in range(n):
            link.send(b"x" * 300)
            got = []
            while not got:
                got = link.recv_chunks(1.0)
        took = time.monotonic() - t0
        link.close()
        return took / n, link.spin_counts["backoffs"], int(echo.stdout.readline())
    finally:
        os.sched_setaffinity(0, mask)
        echo.wait(10)
        if hog is not None:
            hog.kill()
            hog.wait()


def test_two_spinners_on_one_core_take_turns():
    """Each poll yields the core: the peer on it runs at once, not at the end of our spin (which
    would make every exchange last the 2 ms budget)."""
    mean, _, _ = _pinned_lockstep(0.002, busy=False)
    assert mean < 0.001, mean


def test_a_busy_process_on_the_core_stops_the_spinning():
    """A busy loop on the same core takes it for a time slice at each sched_yield: both ends back
    off (without that, an exchange took 1.6 ms here, against 0.13 ms blocking)."""
    mean, mine, echo = _pinned_lockstep(0.0005, busy=True)
    assert mine >= 1 and echo >= 1, (mine, echo)
