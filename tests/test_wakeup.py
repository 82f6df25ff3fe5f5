"""protocol/wakeup.py: waits that always end, and that a signal ends at once (issue 10, item 1).

The mechanism behind the hang: CPython 3.11's SimpleQueue.get(timeout) blocks for ever when a
signal handler runs past the wait's deadline. These tests give our waits exactly that signal
(a handler that outlives the deadline) and a signal during a long wait. Each runs in a child
interpreter, so that a wait that does hang costs its timeout, not the suite."""
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PRELUDE = """
import os, signal, threading, time
from protocol.wakeup import Inbox, install_signal_wakeup, wait_readable, signal_count
def fire(after_s, handler_s=0.0):
    signal.signal(signal.SIGUSR1, lambda s, f: time.sleep(handler_s))
    threading.Timer(after_s, os.kill, (os.getpid(), signal.SIGUSR1)).start()
"""


def run_child(body: str, timeout_s: float = 10.0) -> str:
    code = PRELUDE + textwrap.dedent(body)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_inbox_wait_ends_when_a_handler_outlives_its_deadline():
    # the signal lands 1 ms into a 5 ms wait and its handler takes 10 ms: SimpleQueue.get never
    # returns from this; the inbox returns empty-handed once the handler is done
    out = run_child("""
        q = Inbox()
        fire(0.001, handler_s=0.010)
        t0 = time.monotonic(); got = q.take(0.005, 10); dt = time.monotonic() - t0
        print(got, dt < 1.0)
    """)
    assert out == "[] True"


def test_signal_ends_a_long_wait_at_once():
    out = run_child("""
        install_signal_wakeup()
        q = Inbox()
        fire(0.2)
        t0 = time.monotonic(); q.take(5.0, 10); dt = time.monotonic() - t0
        print(0.15 < dt < 1.0, signal_count())
    """)
    assert out == "True 1"


def test_signal_from_another_thread_ends_the_main_threads_wait():
    # zenoh's threads can take a process-directed signal; then the main thread's select() sees no
    # EINTR, only the wake-up pipe
    out = run_child("""
        install_signal_wakeup()
        signal.signal(signal.SIGUSR1, lambda s, f: None)
        threading.Timer(0.2, signal.raise_signal, (signal.SIGUSR1,)).start()
        t0 = time.monotonic(); wait_readable([], 5.0); print(time.monotonic() - t0 < 1.0)
    """)
    assert out == "True"


def test_link_recv_returns_at_the_signal_not_at_its_timeout():
    out = run_child("""
        from protocol.links import open_link
        install_signal_wakeup()
        from sitl.processes import free_port
        server = f"tcpin:127.0.0.1:{free_port()}"
        urls = ["loopback:a", "udpin:127.0.0.1:0", server, server.replace("tcpin", "tcp"),
                f"tcp:127.0.0.1:{free_port()}"]           # the last: no server there
        links = []
        for url in urls:
            link = open_link(url)
            links.append(link)
            fire(0.2)
            t0 = time.monotonic(); got = link.recv(5.0); dt = time.monotonic() - t0
            print(url, got, 0.15 < dt < 1.0)
        for link in links:
            link.close()
    """)
    assert [line.split(" ", 1)[1] for line in out.splitlines()] == ["[] True"] * 5, out


def test_inbox_hands_over_from_another_thread_in_order():
    out = run_child("""
        q = Inbox()
        def producer():
            for i in range(5000):
                q.put(i.to_bytes(4, "little"))
        threading.Thread(target=producer).start()
        got = []
        deadline = time.monotonic() + 5.0
        while len(got) < 5000 and time.monotonic() < deadline:
            got += q.take(0.1, 1024)
        print(len(got), [int.from_bytes(b, "little") for b in got] == list(range(5000)))
        q.close(); q.put(b"after close"); print(q.take(0.0, 10))
    """)
    assert out.splitlines() == ["5000 True", "[]"]
