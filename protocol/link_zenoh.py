"""Zenoh link: raw MAVLink 2 frames as zenoh payloads, one key per direction and vehicle.

Key convention (no MAVLink-over-zenoh standard exists, so we define one), for a prefix such as
``vamex/1`` (one id per vehicle keeps several vehicles apart on one bus):

    <prefix>/sim        simulator -> flight software (HIL_STATE_QUATERNION, ROPE_STATE)
    <prefix>/fsw        flight software -> simulator (HIL_ACTUATOR_CONTROLS)
    <prefix>/gcs/up     ground station -> flight software
    <prefix>/gcs/down   flight software -> ground station

A role picks which key a link publishes on and which it subscribes to (ROLE_KEYS), or pass
pub_key/sub_key. One send() is one put(): the frames of a lockstep step travel as one sample.

The session is a zenoh peer with no router by default, multicast scouting on so processes on one
machine find each other; to span machines or to isolate test runs, turn scouting off and list
listen/connect endpoints (``tcp/10.0.0.2:7447``). Publishers are declared express (no batching
delay). Congestion control (``congestion=block|drop``) depends on the role by default:

* lockstep roles (sim, fsw): BLOCK. zenoh's DROP gives up on a sample that waits more than 1 ms
  for the transmit queue, which on a busy machine loses samples in bursts (measured: 158 of
  6,000 frames sent ten at a time with the CPU saturated, 0 with BLOCK). BLOCK waits instead, for
  at most the transport's wait_before_close (5 s), after which zenoh closes the connection; in
  lockstep the simulator waits for the answer anyway, and a peer that dies closes its socket.
* ground-station roles (gcs, fsw-gcs) and explicit keys: DROP (zenoh's default). A stalled ground
  station must never stall the single-threaded flight software (and with it the lockstep); the
  MAVLink mission, parameter and command protocols re-send what is lost.
"""

from __future__ import annotations

import json
import threading
import time
import weakref
from urllib.parse import parse_qs

import zenoh

from protocol.links import MAX_CHUNKS_PER_RECV, Link, LinkError
from protocol.wakeup import Inbox, signal_count, wait_readable

# role -> (key suffix published on, key suffix subscribed to)
ROLE_KEYS = {
    "sim": ("sim", "fsw"),
    "fsw": ("fsw", "sim"),
    "gcs": ("gcs/up", "gcs/down"),  # the ground station
    "fsw-gcs": ("gcs/down", "gcs/up"),  # the flight software's ground-station side
}

# publisher congestion control by URL value, and the default per role (see the module docstring)
CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}
DEFAULT_CONGESTION = {"sim": "block", "fsw": "block", "gcs": "drop", "fsw-gcs": "drop"}

# how a link takes its samples by URL value (rx=), and the default per role: the lockstep roles
# read zenoh's FIFO channel themselves (no Python runs on zenoh's thread, no hand-over between
# threads: measured 0.74x the callback's round trip on zenoh's default runtime, 0.69x on the
# single runtime thread of protocol/zenoh_runtime.py); the others are fed by a callback, whose
# wait blocks in select() and costs no CPU while idle
RX_MODES = ("fifo", "callback")
DEFAULT_RX = {"sim": "fifo", "fsw": "fifo", "gcs": "callback", "fsw-gcs": "callback"}
# a FIFO wait past the spin polls the channel at growing intervals (on the signal pipe), from the
# first after a send or a sample, kept from wait to wait while nothing comes, up to FIFO_POLL_BUSY_S
# while samples flow (a paced lockstep: a state seen at most that late) and FIFO_POLL_MAX_S after
# FIFO_IDLE_S without one: an idle vamex-fsw polled 8.6 % of a core with a 1 ms cap restarted at
# every wait, against 3.6 % with the callback
FIFO_POLL_FIRST_S, FIFO_POLL_BUSY_S, FIFO_POLL_MAX_S, FIFO_IDLE_S = 20e-6, 200e-6, 2e-3, 1.0
_SIGNALLED = object()      # what a FIFO spin's probe returns when a signal arrived

_TRUE = {"1", "true", "on", "yes"}
_FALSE = {"0", "false", "off", "no"}


def _flag(value: str, name: str, url: str) -> bool:
    v = value.strip().lower()
    if v in _TRUE:
        return True
    if v in _FALSE:
        return False
    raise LinkError(f"{url}: {name}={value!r} is not on/off")


def session_config(
    *,
    mode: str | None = None,
    multicast_scouting: bool | None = None,
    listen: list[str] | tuple[str, ...] | None = None,
    connect: list[str] | tuple[str, ...] | None = None,
    config_file: str | None = None,
    lowlatency: bool | None = None,
) -> zenoh.Config:
    """A zenoh Config: from config_file if given, else peer mode with multicast scouting on;
    then each argument that is not None overrides.

    lowlatency=True switches the unicast transport to zenoh's low-latency mode (no batching
    queue, no QoS priorities, no fragmentation: every message must fit one batch, which our
    MAVLink steps do). A peer without it still connects (tested). Measured by bench/lockstep.py
    against the default transport."""
    if config_file is not None:
        cfg = zenoh.Config.from_file(config_file)
    else:
        cfg = zenoh.Config()
        mode = "peer" if mode is None else mode
        multicast_scouting = True if multicast_scouting is None else multicast_scouting
    if mode is not None:
        cfg.insert_json5("mode", json.dumps(mode))
    if multicast_scouting is not None:
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    if listen is not None:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect is not None:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if lowlatency is not None:
        cfg.insert_json5("transport/unicast/lowlatency", json.dumps(bool(lowlatency)))
        if lowlatency:
            cfg.insert_json5("transport/unicast/qos/enabled", "false")  # required by lowlatency
    return cfg


# URL parameters that configure the session (links with equal values may share one session)
SESSION_PARAMS = ("mode", "scouting", "multicast", "listen", "connect", "config", "lowlatency")


def session_options(url: str, params: dict[str, list[str]] | None = None) -> dict:
    """session_config() keyword arguments from the session parameters of a zenoh URL."""
    q = parse_qs(url.partition("?")[2], keep_blank_values=True) if params is None else params
    kw: dict = {}
    if "mode" in q:
        kw["mode"] = q["mode"][-1]
    for key in ("scouting", "multicast"):
        if key in q:
            kw["multicast_scouting"] = _flag(q[key][-1], key, url)
    for key in ("listen", "connect"):
        if key in q:
            kw[key] = [ep for v in q[key] for ep in v.split(",") if ep]
    if "config" in q:
        kw["config_file"] = q["config"][-1]
    if "lowlatency" in q:
        kw["lowlatency"] = _flag(q["lowlatency"][-1], "lowlatency", url)
    return kw


def open_session(url: str) -> zenoh.Session:
    """A zenoh session configured by the session parameters of a zenoh URL."""
    try:
        return zenoh.open(session_config(**session_options(url)))
    except LinkError:
        raise
    except Exception as exc:  # zenoh.ZError: bad config file, endpoint in use, ...
        raise LinkError(f"{url}: cannot open zenoh session: {exc}") from None


# A zenoh session still open when the interpreter finalises (with a Python callback subscriber)
# hangs the process at exit. threading's pre-shutdown hook runs before that point, unlike atexit
# (measured: atexit is too late), so close whatever the program forgot.
_open_links: "weakref.WeakSet[ZenohLink]" = weakref.WeakSet()
_hook_lock = threading.Lock()
_hook_installed = False


def _close_forgotten_links() -> None:
    for link in list(_open_links):
        try:
            link.close()
        except Exception:
            pass


def _install_exit_hook() -> None:
    global _hook_installed
    with _hook_lock:
        if not _hook_installed:
            register = getattr(threading, "_register_atexit", None)
            if register is not None:
                register(_close_forgotten_links)
            else:  # pragma: no cover - CPython >= 3.9 has it
                import atexit

                atexit.register(_close_forgotten_links)
            _hook_installed = True


class ZenohLink(Link):
    datagram = True  # one sample = one send()

    def __init__(
        self,
        url: str,
        prefix: str,
        *,
        role: str | None = None,
        pub_key: str | None = None,
        sub_key: str | None = None,
        session: zenoh.Session | None = None,
        mode: str | None = None,
        multicast_scouting: bool | None = None,
        listen: list[str] | tuple[str, ...] | None = None,
        connect: list[str] | tuple[str, ...] | None = None,
        config_file: str | None = None,
        lowlatency: bool | None = None,
        express: bool = True,
        congestion: str | None = None,
        rx: str | None = None,
        **kw,
    ) -> None:
        super().__init__(url, **kw)
        prefix = prefix.strip("/")
        if role is not None:
            if role not in ROLE_KEYS:
                raise LinkError(f"{url}: unknown role {role!r} (one of {', '.join(ROLE_KEYS)})")
            pub_suffix, sub_suffix = ROLE_KEYS[role]
            pub_key = pub_key or f"{prefix}/{pub_suffix}"
            sub_key = sub_key or f"{prefix}/{sub_suffix}"
        if not pub_key or not sub_key:
            raise LinkError(f"{url}: give a role ({', '.join(ROLE_KEYS)}) or both pub_key and sub_key")
        if pub_key == sub_key:
            raise LinkError(f"{url}: publishing and subscribing on {pub_key} would hear ourselves")
        if congestion is None:
            congestion = DEFAULT_CONGESTION.get(role, "drop")
        if congestion not in CONGESTION:
            raise LinkError(f"{url}: congestion={congestion!r} is not one of {', '.join(CONGESTION)}")
        self.congestion = congestion
        rx = DEFAULT_RX.get(role, "callback") if rx is None else rx
        if rx not in RX_MODES:
            raise LinkError(f"{url}: rx={rx!r} is not one of {', '.join(RX_MODES)}")
        self.rx = rx
        self._fifo_pause = FIFO_POLL_FIRST_S
        self._fifo_last = 0.0       # perf_counter time of the last sample taken
        self.pub_key, self.sub_key = pub_key, sub_key
        self._owns_session = session is None
        if session is None:
            cfg = session_config(
                mode=mode,
                multicast_scouting=multicast_scouting,
                listen=listen,
                connect=connect,
                config_file=config_file,
                lowlatency=lowlatency,
            )
            try:
                session = zenoh.open(cfg)
            except Exception as exc:  # zenoh.ZError: e.g. listen endpoint in use
                raise LinkError(f"{url}: cannot open zenoh session: {exc}") from None
        self.session = session
        # fed from zenoh's callback thread; not a queue.SimpleQueue, whose get(timeout) can block
        # for ever after a signal (protocol/wakeup.py)
        self._inbox = Inbox()
        inbox_put = self._inbox.put
        try:
            if rx == "fifo":                  # zenoh's default handler: a FIFO channel we poll
                self._sub = session.declare_subscriber(sub_key)
            else:
                self._sub = session.declare_subscriber(sub_key, lambda sample: inbox_put(sample.payload.to_bytes()))
            self._pub = session.declare_publisher(pub_key, express=express, congestion_control=CONGESTION[congestion])
        except Exception as exc:
            if self._owns_session:
                session.close()
            self._inbox.close()
            raise LinkError(f"{url}: cannot declare {pub_key}/{sub_key}: {exc}") from None
        _install_exit_hook()
        _open_links.add(self)

    @classmethod
    def from_url(cls, url: str, **kw) -> "ZenohLink":
        """zenoh/<prefix>?role=..&mode=..&scouting=on|off&listen=EP,EP&connect=EP&config=FILE
        &lowlatency=on|off&express=on|off&congestion=block|drop&rx=fifo|callback&pub=KEY&sub=KEY

        Keyword arguments win over URL parameters.
        """
        body = url[len("zenoh/") :]
        prefix, _, query = body.partition("?")
        if not prefix.strip("/"):
            raise LinkError(f"{url}: expected zenoh/<key-prefix>")
        params = parse_qs(query, keep_blank_values=True)
        opts: dict = session_options(url, params)
        for key, values in params.items():
            value = values[-1]
            if key in SESSION_PARAMS:
                continue
            if key == "role":
                opts["role"] = value
            elif key == "express":
                opts["express"] = _flag(value, key, url)
            elif key == "congestion":
                opts["congestion"] = value
            elif key == "rx":
                opts["rx"] = value
            elif key in ("pub", "sub"):
                opts[f"{key}_key"] = value
            else:
                raise LinkError(f"{url}: unknown parameter {key!r}")
        opts.update(kw)
        return cls(url, prefix, **opts)

    def ready(self) -> bool:
        """A subscriber matching our publisher is known (a put now would be delivered)."""
        if self._closed:
            return False
        try:
            return bool(self._pub.matching_status.matching)
        except Exception:
            return False

    def _transmit(self, data: bytes) -> bool:
        self._fifo_pause = FIFO_POLL_FIRST_S      # an answer may be due: poll often again
        try:
            self._pub.put(data)
            return True
        except Exception:  # session closing underneath us
            return False

    def _receive(self, timeout_s: float) -> list[bytes]:
        if self.rx != "fifo":
            return self._inbox.take(timeout_s, MAX_CHUNKS_PER_RECV)
        if self._closed:
            return []
        take = self._sub.try_recv
        try:
            sample = take()
            if sample is None and timeout_s > 0.0:
                sample = self._wait_fifo(take, timeout_s)
            chunks = []
            if sample is not None:
                self._fifo_pause = FIFO_POLL_FIRST_S
                self._fifo_last = time.perf_counter()
            while sample is not None:
                chunks.append(sample.payload.to_bytes())
                if len(chunks) >= MAX_CHUNKS_PER_RECV:
                    break
                sample = take()
        except Exception:                    # the session closing underneath us: no busy loop in recv()
            wait_readable((), timeout_s)
            return []
        return chunks

    def _wait_fifo(self, take, timeout_s: float):
        """The first sample within timeout_s, or None: a spin after a send (SpinWait.spin), then
        polls at growing intervals, each wait on the signal pipe, so that a signal ends it."""
        signals = signal_count()

        def probe():
            got = take()
            if got is not None:
                return got
            wait_readable((), 0.0)            # takes a signal's wake-up byte, if one came
            return _SIGNALLED if signal_count() != signals else None

        sample, timeout_s = self._spin.spin(probe, timeout_s, interrupted=_SIGNALLED)
        if sample is _SIGNALLED:
            return None
        if sample is not None:
            return sample
        now = time.perf_counter()
        end = now + timeout_s
        cap = FIFO_POLL_MAX_S if now - self._fifo_last > FIFO_IDLE_S else FIFO_POLL_BUSY_S
        while True:
            sample = take()
            if sample is not None:
                return sample
            left = end - time.perf_counter()
            if left <= 0.0 or signal_count() != signals:
                return None
            pause = self._fifo_pause
            wait_readable([], min(pause, left))
            self._fifo_pause = min(2.0 * pause, cap)

    def _close(self) -> None:
        _open_links.discard(self)
        for entity in (self._sub, self._pub):
            try:
                entity.undeclare()
            except Exception:
                pass
        if self._owns_session:
            try:
                self.session.close()
            except Exception:
                pass
        self._inbox.close()
