"""Waits that always end, and that a signal ends at once.

Why (issue 10, item 1; docs/reliability.md, "Shutdown"): CPython 3.11's ``SimpleQueue.get(timeout)``
recomputes its timeout after a signal handler has run, and when the deadline has passed by then,
the negative remainder means "block for ever" (threading.Lock.acquire checks for that; SimpleQueue
does not). A handler that only sets a stop flag, like vamex-sim's and vamex-fsw's, therefore left
the main thread blocked for good whenever SIGTERM arrived in the last microseconds of a wait, and
every further signal repeated it (``tests/test_wakeup.py`` reproduces it in a second). So no wait
of ours blocks in a lock: every one goes through ``wait_readable`` (select(), whose retry after
EINTR handles an expired deadline), and the data handed over from zenoh's callback thread comes
through an ``Inbox`` whose wake-up is a byte in a pipe.

A signal can also land on one of zenoh's threads instead of the main thread; then no wait of the
main thread is interrupted at all. ``install_signal_wakeup()`` (main thread, once, by each
program that handles signals) has the interpreter write a byte into a pipe for every signal
(signal.set_wakeup_fd); ``wait_readable`` watches that pipe too, so a wait ends as soon as any
signal arrives, on whatever thread, and the program's handler has run before the caller looks at
its stop flag. ``signal_count()`` lets a caller with a loop of waits (Link.recv) notice it.

``SpinWait`` is wait_readable with a short, bounded spin first, for the simulator link's waits for
an answer (issue 12; docs/processes.md, "Waiting: block or spin").
"""

from __future__ import annotations

import collections
import os
import select
import signal
import threading
import time

_signal_fd: int | None = None   # read end of the pipe the interpreter writes a byte into per signal
_signals_seen = 0               # signal wake-ups taken out of that pipe so far


def install_signal_wakeup() -> None:
    """Make every signal end the current wait_readable() (call once, from the main thread)."""
    global _signal_fd
    if _signal_fd is not None:
        return
    r, w = os.pipe()
    os.set_blocking(r, False)
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    _signal_fd = r


def signal_count() -> int:
    """How many times a wait was ended by a signal (a caller compares two readings)."""
    return _signals_seen


def _drain(fd: int) -> int:
    n = 0
    try:
        while True:
            got = os.read(fd, 4096)
            if not got:
                return n
            n += len(got)
    except (BlockingIOError, InterruptedError):
        return n
    except OSError:  # closed underneath us
        return n


def wait_readable(fds: list, timeout_s: float) -> list:
    """select() for reading on fds (file descriptors or sockets) for at most timeout_s.

    Returns the readable ones among fds; returns early, with none, when a signal arrived (after
    install_signal_wakeup). Never raises for a closed or invalid descriptor: that reads as
    "nothing readable" (the caller's own read then sees the error)."""
    global _signals_seen
    watch = list(fds)
    sig = _signal_fd
    if sig is not None:
        watch.append(sig)
    try:
        readable, _, _ = select.select(watch, [], [], max(0.0, timeout_s))
    except (OSError, ValueError):
        return []
    if sig is not None and sig in readable:
        if _drain(sig):
            _signals_seen += 1
        readable = [f for f in readable if f != sig]
    return readable


def _fileno(f) -> int:
    return f if isinstance(f, int) else f.fileno()


class SpinWait:
    """wait_readable(fds, timeout_s) that first polls fds without blocking for up to budget_s.

    Why: a blocking wait costs a wake-up of the idle CPU, about 15 us of a lockstep exchange on
    loopback; an answer that arrives while we poll costs none. Bounds, so that the spin never takes
    a core another process needs (docs/processes.md, "Waiting: block or spin"):
    - only the first wait after arm() spins: the link arms it when it sends, since an answer is due
      then (a wait for the clock, such as vamex-sim's pacing, or an idle link, never spins);
    - every poll is followed by sched_yield(), so a peer sharing this core runs at once;
    - after MISSES spinning waits in a row that saw nothing within the budget (a slow, loaded or
      absent peer), or after one that lost the core for more than half the budget (more runnable
      processes than cores), no wait spins for a pause, then one tries again; each try that
      misses doubles the pause, up to PAUSE_MAX_S; an answer that came during the spin, the core
      kept, ends the back-off (one already there when the wait began tells nothing).
    A signal ends the spin at once, as it ends wait_readable. budget_s = 0: exactly wait_readable.
    """

    MISSES = 8
    PAUSE_FIRST_S = 0.01
    PAUSE_MAX_S = 0.25

    def __init__(self, budget_s: float = 0.0) -> None:
        self.budget_s = budget_s
        self.spins = 0              # waits that spun
        self.hits = 0               # ... and saw their fds readable within the budget
        self.backoffs = 0           # pauses begun
        self._armed = False
        self._misses = 0            # spinning waits in a row that saw nothing
        self._pause_s = self.PAUSE_FIRST_S
        self._resume_at = 0.0       # perf_counter time before which no wait spins
        self._key: tuple | None = None
        self._poll = None

    def arm(self) -> None:
        """The next wait may spin (an answer to what was just sent is due)."""
        self._armed = True

    def wait(self, fds: list, timeout_s: float) -> list:
        """The readable ones among fds, within timeout_s (as wait_readable)."""
        if self._armed and timeout_s > 0.0:          # a poll (timeout 0) leaves the arm for the wait
            self._armed = False
            if self.budget_s > 0.0:
                start = time.perf_counter()
                if start >= self._resume_at:
                    readable = self._spin(fds, start, min(self.budget_s, timeout_s))
                    if readable is not None:
                        return readable
                    timeout_s -= time.perf_counter() - start
        return wait_readable(fds, timeout_s)

    def _spin(self, fds: list, start: float, budget_s: float) -> list | None:
        """Poll fds and the signal pipe until one is readable (the readable fds, without the
        pipe) or budget_s has passed (None)."""
        poll = self._poller(fds)
        if poll is None:
            return None
        self.spins += 1
        end = start + budget_s
        cpu0 = time.thread_time()
        yield_ = os.sched_yield
        clock = time.perf_counter
        polls = 0
        while True:
            ready = poll(0)
            if ready:
                readable = self._readable(fds, ready)
                if readable:                  # not a signal alone
                    self.hits += 1
                    if polls:                 # the spin waited for it (one there at once tells nothing)
                        self._judge(clock() - start, time.thread_time() - cpu0, answered=True)
                return readable
            polls += 1
            yield_()                          # a peer on this core runs now, not at our slice's end
            now = clock()
            if now >= end:
                self._judge(now - start, time.thread_time() - cpu0, answered=False)
                return None

    def spin(self, probe, timeout_s: float, interrupted=None):
        """For a wait that is not on descriptors (a zenoh FIFO handler): call probe() until it
        returns something other than None or the budget has passed, with the arm, yields and
        back-off of wait(). Returns (what probe returned or None, the part of timeout_s left).
        probe() returning `interrupted` (a signal came) ends the spin without judging it."""
        if not (self._armed and timeout_s > 0.0):
            return None, timeout_s
        self._armed = False
        start = time.perf_counter()
        if self.budget_s <= 0.0 or start < self._resume_at:
            return None, timeout_s
        self.spins += 1
        end = start + min(self.budget_s, timeout_s)
        cpu0 = time.thread_time()
        yield_ = os.sched_yield
        clock = time.perf_counter
        polls = 0
        while True:
            got = probe()
            if got is not None and got is interrupted:
                return got, timeout_s - (clock() - start)
            if got is not None:
                self.hits += 1
                if polls:                     # the spin waited for it (one there at once tells nothing)
                    self._judge(clock() - start, time.thread_time() - cpu0, answered=True)
                return got, timeout_s - (clock() - start)
            polls += 1
            yield_()
            now = clock()
            if now >= end:
                self._judge(now - start, time.thread_time() - cpu0, answered=False)
                return None, timeout_s - (now - start)

    def _poller(self, fds: list):
        """A poll() over fds and the signal pipe, kept while they stay the same; None if an fd
        is closed (the caller's read then sees the error)."""
        try:
            key = (tuple(_fileno(f) for f in fds), _signal_fd)
        except (OSError, ValueError):
            return None
        if key != self._key:
            p = select.poll()
            try:
                for fd in key[0] + (() if _signal_fd is None else (_signal_fd,)):
                    p.register(fd, select.POLLIN)
            except (OSError, ValueError):
                return None
            self._key, self._poll = key, p.poll
        return self._poll

    def _readable(self, fds: list, ready: list) -> list:
        global _signals_seen
        fired = {fd for fd, _ in ready}
        sig = _signal_fd
        if sig is not None and sig in fired and _drain(sig):
            _signals_seen += 1
        return [f for f in fds if _fileno(f) in fired]

    def _judge(self, wall_s: float, cpu_s: float, answered: bool) -> None:
        """Back off after MISSES misses in a row, or at once when another process had our core
        for more than half the budget: sched_yield gave it to one that kept it for its time slice
        (more runnable processes than cores), so spinning takes a core someone needs and makes us
        late for the answer. (A vCPU waking from idle loses tens of us: not that.)"""
        if wall_s - cpu_s > 0.5 * self.budget_s:
            self._misses = self.MISSES
        elif answered:
            self._misses = 0
            self._pause_s = self.PAUSE_FIRST_S
            return
        else:
            self._misses += 1
        if self._misses >= self.MISSES:
            self.backoffs += 1
            self._resume_at = time.perf_counter() + self._pause_s
            self._pause_s = min(2.0 * self._pause_s, self.PAUSE_MAX_S)
            self._misses = self.MISSES - 1    # so that the first try after the pause decides


class Inbox:
    """Chunks put by another thread (zenoh's callback), taken by the link's thread.

    put() appends to a deque and writes one byte into a pipe; take() waits on that pipe with
    wait_readable(). A deque append and a pipe write cost about a microsecond each, next to the
    ~190 us of a zenoh round trip. Once closed, put() drops what it is given.
    """

    def __init__(self) -> None:
        self._items: collections.deque[bytes] = collections.deque()
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)
        self._lock = threading.Lock()  # a put() racing close() never writes into a reused descriptor
        self._closed = False

    def put(self, chunk: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            self._items.append(chunk)
            try:
                os.write(self._w, b"\0")
            except (BlockingIOError, InterruptedError):
                pass  # the pipe is full of wake-ups already; the reader finds the items anyway

    def take(self, timeout_s: float, limit: int) -> list[bytes]:
        """Wait up to timeout_s for a chunk (less if a signal arrives), then take what is there,
        at most limit chunks."""
        items = self._items
        if not items and timeout_s > 0.0 and not self._closed:
            wait_readable([self._r], timeout_s)
        if not self._closed:
            _drain(self._r)  # before popping: a put() after this leaves its byte for the next wait
        out = []
        pop = items.popleft
        while items and len(out) < limit:
            out.append(pop())
        return out

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            os.close(self._r)
            os.close(self._w)
