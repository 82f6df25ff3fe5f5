"""Links: move raw MAVLink 2 frames over a transport chosen by URL, as pymavlink/MAVProxy do.

    link = open_link("udpin:0.0.0.0:14550")
    link = open_link("zenoh/vamex/1?role=fsw&scouting=off&connect=tcp/127.0.0.1:7447")
    link.send_messages([state_msg, rope_msg])     # the frames of one step go in ONE send
    for msg in link.recv(timeout_s=0.01): ...     # parsed messages of the vamex dialect
    link.close()

URLs (``open_link``):

    zenoh/<key-prefix>[?role=..&mode=..&scouting=on|off&listen=EP[,EP]&connect=EP[,EP]&config=FILE]
    udpin:HOST:PORT      listen; replies go to the last peer heard (pymavlink's udpin)
    udpout:HOST:PORT     send to HOST:PORT; replies are read on our ephemeral port
    tcpin:HOST:PORT      server, one client at a time; survives a client leaving
    tcp:HOST:PORT        client; reconnects when the server comes back
    loopback:NAME        in-memory pair inside one process: the first open is one end, the second the other

Every link gives the same guarantees: ``recv`` returns within its timeout and never raises on the
bytes it receives (corrupt frames are dropped and counted in ``link.stats``); ``send`` never raises
because the peer is gone (the drop is counted); ``peer_alive`` says whether a valid frame arrived
from a connected peer within ``peer_timeout_s``. A link is used from one thread.
``link.enable_signing(signer, link_id, accept_unsigned)`` turns on MAVLink 2 signing
(protocol/signing.py).
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from typing import Callable, Iterable

from protocol import mavlink_vamex
from protocol.frames import FrameParser, RxCounters, count_frames
from protocol.hot_codec import LAYOUTS, ParseCounters, encode_frame, pack_message, parse_frames
from protocol.signing import LinkSigning, Signer, accept_nothing
from protocol.wakeup import Inbox, SpinWait, signal_count, wait_readable

DEFAULT_PEER_TIMEOUT_S = 2.0  # a MAVLink GCS declares a link lost after a few missed 1 Hz heartbeats
DEFAULT_SOURCE_SYSTEM = 1
DEFAULT_SOURCE_COMPONENT = 1
# how long the simulator link's waits for an answer poll before they block (vamex-sim and
# vamex-fsw --spin-us; docs/processes.md, "Waiting: block or spin")
DEFAULT_SPIN_US = 200.0
# chunks taken per recv() at most, so that a flooding peer cannot keep recv() from returning
MAX_CHUNKS_PER_RECV = 1024


class LinkError(Exception):
    """A link cannot be opened, or is used after close (not raised for peer or data trouble)."""


@dataclass
class LinkStats(RxCounters):
    """Counters of one link. rx_* come from the frame parser (see protocol.frames.RxCounters)."""

    tx_sends: int = 0  # send() calls handed to the transport
    tx_frames: int = 0  # frames in them
    tx_bytes: int = 0
    tx_dropped: int = 0  # send() calls dropped: no peer, peer gone, or transport error
    tx_unpackable: int = 0  # messages left out of a send because a field does not fit its wire type
    rx_chunks: int = 0  # datagrams / samples / stream reads received
    rx_bytes: int = 0
    connects: int = 0  # peers accepted or (re)connected (TCP)
    disconnects: int = 0  # peers lost (TCP)
    rejected: int = 0  # connections turned away (tcpin: a live client is being served)

    def as_dict(self) -> dict:
        return asdict(self)


class Link(ABC):
    """One bidirectional MAVLink connection. Transports implement the four underscore methods."""

    #: True when each received chunk is a complete unit (UDP datagram, zenoh sample): a frame cut
    #: off at its end is truncated. False for byte streams (TCP), where it continues later.
    datagram = True

    def __init__(
        self,
        url: str,
        *,
        source_system: int = DEFAULT_SOURCE_SYSTEM,
        source_component: int = DEFAULT_SOURCE_COMPONENT,
        peer_timeout_s: float = DEFAULT_PEER_TIMEOUT_S,
    ) -> None:
        self.url = url
        self.stats = LinkStats()
        self.peer_timeout_s = float(peer_timeout_s)
        # packing state (sequence numbers, our ids); separate from the parser's MAVLink object so
        # that sending never disturbs a half-parsed incoming frame
        self.mav = mavlink_vamex.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._parser = FrameParser(mavlink_vamex.MAVLink(None), self.stats)
        self._signer: Signer | None = None
        #: True: the lockstep messages arrive as hot_codec.LightMessage tuples instead of pymavlink
        #: objects (a datagram link without signing; the simulator link of both shells sets it)
        self.light = False
        self.parse_ns = 0         # time spent parsing received chunks (not waiting for them)
        self._packed = 0          # frames in what pack() returned last
        self._last_rx: float | None = None
        self._closed = False
        self._spin = SpinWait()   # the socket links' waits (protocol/wakeup.py); budget 0: block at once

    # --- transport hooks -------------------------------------------------------------------
    @abstractmethod
    def _transmit(self, data: bytes) -> bool:
        """Hand data to the transport as one unit; False if it could not go anywhere."""

    @abstractmethod
    def _receive(self, timeout_s: float) -> list[bytes]:
        """Wait up to timeout_s for data, then return every chunk available without waiting."""

    @abstractmethod
    def _close(self) -> None:
        """Release the transport."""

    def _connected(self) -> bool:
        """Whether a peer is attached now (TCP connection, loopback end open)."""
        return True

    def ready(self) -> bool:
        """Whether a send now would reach a peer (zenoh: a matching subscriber exists)."""
        return self._connected()

    # --- public API ------------------------------------------------------------------------
    def send(self, data: bytes | bytearray, frames: int | None = None) -> bool:
        """Send raw bytes (normally whole frames) in one transport operation. frames: how many
        frames data holds, when the caller knows (pack() does); otherwise they are counted."""
        self._check_open()
        if not data:
            return True
        data = bytes(data)
        if self._transmit(data):
            self._spin.arm()      # an answer may be due: the next wait may spin
            self.stats.tx_sends += 1
            self.stats.tx_frames += count_frames(data) if frames is None else frames
            self.stats.tx_bytes += len(data)
            return True
        self.stats.tx_dropped += 1
        return False

    @property
    def spin_s(self) -> float:
        """How long a wait for an answer polls before it blocks (socket links; 0, the default:
        block at once). The simulator link of both programs sets it (--spin-us)."""
        return self._spin.budget_s

    @spin_s.setter
    def spin_s(self, seconds: float) -> None:
        self._spin.budget_s = max(0.0, float(seconds))

    @property
    def spin_counts(self) -> dict:
        """Waits that spun, those answered within the budget, and back-offs begun."""
        sp = self._spin
        return {"spins": sp.spins, "hits": sp.hits, "backoffs": sp.backoffs}

    @property
    def signed(self) -> bool:
        """Whether pack() signs (enable_signing was called): raw frames would go out unsigned."""
        return self._signer is not None

    def enable_signing(self, signer: Signer, link_id: int = 0,
                       accept_unsigned: Callable[[int], bool] = accept_nothing) -> None:
        """MAVLink 2 signing from now on (protocol/signing.py): what pack() frames is signed with
        link_id; received frames are checked: an unsigned one is passed on only if
        accept_unsigned(msg_id), one with a wrong signature or a replayed timestamp never; what
        is dropped is counted (stats.rx_refused). Raw bytes given to send() go out as they are."""
        sg = LinkSigning(signer, link_id, accept_unsigned)
        self._parser.signing = sg
        self._signer = signer
        s = self.mav.signing  # pymavlink's packer signs; we give it each frame's timestamp
        s.secret_key, s.link_id, s.sign_outgoing = signer.key, sg.link_id, True

    def pack(self, msgs: Iterable) -> bytes:
        """Frame messages with this link's system/component ids and sequence numbers (signed
        when enable_signing was called)."""
        out = []
        signer = self._signer
        mav = self.mav
        for m in msgs:
            try:
                if signer is not None:
                    mav.signing.timestamp = signer.next_timestamp()
                    frame = m.pack(mav)
                else:
                    # the lockstep messages without pymavlink's per-field Python and CRC loop
                    # (the same bytes: protocol/hot_codec.py); the rest through pymavlink
                    frame = pack_message(m, mav.seq, mav.srcSystem, mav.srcComponent) or m.pack(mav)
            except Exception:  # a field out of its wire range (struct.error, ...): skip only this one
                self.stats.tx_unpackable += 1
                continue
            out.append(frame)
            mav.seq = (mav.seq + 1) % 256
        self._packed = len(out)
        return b"".join(out)

    def pack_values(self, msg_id: int, values) -> bytes:
        """pack() of the one lockstep message (protocol/hot_codec.LAYOUTS) whose wire values
        these are, without building its message object: the same bytes and sequence numbers."""
        if self._signer is not None:
            return self.pack((LAYOUTS[msg_id].message(values),))
        mav = self.mav
        try:
            frame = encode_frame(msg_id, values, mav.seq, mav.srcSystem, mav.srcComponent)
        except Exception:  # as pack(): a value out of its wire range leaves the message out
            self.stats.tx_unpackable += 1
            self._packed = 0
            return b""
        mav.seq = (mav.seq + 1) % 256
        self._packed = 1
        return frame

    def send_messages(self, msgs: Iterable) -> bytes:
        """Pack messages and send them together in ONE send; returns the bytes (e.g. for a tlog)."""
        data = self.pack(msgs)
        self.send(data, self._packed)
        return data

    def recv(self, timeout_s: float = 0.0) -> list:
        """Messages received within timeout_s (returns as soon as at least one is there, or as
        soon as a signal arrives: protocol/wakeup.py).

        An empty list means nothing valid arrived in time. Never raises on received bytes.
        """
        self._check_open()
        deadline = time.monotonic() + max(0.0, float(timeout_s))
        signals = signal_count()
        while True:
            remaining = deadline - time.monotonic()
            chunks = self._receive(max(0.0, remaining))
            msgs: list = []
            for chunk in chunks:
                msgs.extend(self.parse(chunk))
            if msgs or remaining <= 0.0 or signal_count() != signals:
                return msgs

    def recv_chunks(self, timeout_s: float = 0.0) -> list[bytes]:
        """The raw chunks (datagrams, samples, stream reads) received within timeout_s, for a
        caller that decodes some itself (vamex-fsw's compiled step, protocol/hot_decode.py):
        each goes to parse() or is counted with parsed(). Returns early on a signal, as recv."""
        self._check_open()
        return self._receive(max(0.0, float(timeout_s)))

    @property
    def light_parsing(self) -> bool:
        """Whether parse() gives LightMessages (light set, a datagram link, no signing)."""
        return self.light and self.datagram and self._signer is None

    def parse(self, chunk: bytes) -> list:
        """The messages of one received chunk, as recv() returns them; counted in stats."""
        t0 = time.perf_counter_ns()
        self.stats.rx_chunks += 1
        self.stats.rx_bytes += len(chunk)
        if self.light_parsing:
            msgs = self._parse_light(chunk)
        else:
            msgs = self._parser.feed(chunk, end_of_datagram=self.datagram)
        self.parse_ns += time.perf_counter_ns() - t0
        if msgs:
            self._last_rx = time.monotonic()
        return msgs

    def parsed(self, chunk: bytes, frames: int, ns: int) -> None:
        """Count a chunk of good frames that the caller decoded itself, in ns nanoseconds."""
        st = self.stats
        st.rx_chunks += 1
        st.rx_bytes += len(chunk)
        st.rx_frames += frames
        self.parse_ns += ns
        self._last_rx = time.monotonic()

    def _parse_light(self, chunk: bytes) -> list:
        """One datagram through hot_codec.parse_frames: LightMessages for the lockstep messages,
        pymavlink objects (through the frame parser) for the rest, in datagram order; its
        counters added to the link's (an unknown message id counts its false starts: hot_codec)."""
        pc = ParseCounters()
        items, _ = parse_frames(chunk, pc, light=True)
        st = self.stats
        st.rx_frames += pc.frames
        st.rx_bad_crc += pc.bad_crc
        st.rx_truncated += pc.truncated
        st.rx_unknown += pc.unknown
        st.rx_bad_bytes += pc.bad_bytes
        if not pc.raw:
            return items
        out = []
        for item in items:
            if type(item) is tuple:                 # (msg_id, sysid, compid, seq, raw frame)
                out.extend(self._parser.feed(item[4], end_of_datagram=True))
            else:
                out.append(item)
        return out

    def wait_ready(self, timeout_s: float) -> bool:
        """Poll ready() until it holds, timeout_s passes or a signal arrives (start-up handshake
        helper)."""
        deadline = time.monotonic() + timeout_s
        signals = signal_count()
        while not self.ready():
            if time.monotonic() >= deadline or signal_count() != signals:
                return False
            wait_readable([], 0.001)
        return True

    @property
    def peer_alive(self) -> bool:
        """A peer is attached and sent a valid frame less than peer_timeout_s ago."""
        return (
            not self._closed
            and self._connected()
            and self._last_rx is not None
            and time.monotonic() - self._last_rx < self.peer_timeout_s
        )

    @property
    def last_rx_age_s(self) -> float | None:
        """Seconds since the last valid frame, None if none yet."""
        return None if self._last_rx is None else time.monotonic() - self._last_rx

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close()

    def _check_open(self) -> None:
        if self._closed:
            raise LinkError(f"link {self.url} is closed")

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.url}{' closed' if self._closed else ''}>"


# --- loopback --------------------------------------------------------------------------------
class _LoopbackPair:
    def __init__(self) -> None:
        self.inbox = (Inbox(), Inbox())
        self.open = [False, False]
        self.taken = 0


_loopbacks: dict[str, _LoopbackPair] = {}
_loopbacks_lock = threading.Lock()


class LoopbackLink(Link):
    """In-memory link for unit tests; each send is one unit, like a datagram.

    Like a real network, a send while the other end is not open is dropped, not queued.
    """

    def __init__(self, url: str, name: str, **kw) -> None:
        super().__init__(url, **kw)
        with _loopbacks_lock:
            pair = _loopbacks.setdefault(name, _LoopbackPair())
            if pair.taken >= 2:
                raise LinkError(f"loopback:{name} already has two open ends")
            self._end = pair.taken
            pair.taken += 1
            pair.open[self._end] = True
        self._name = name
        self._pair = pair

    def _connected(self) -> bool:
        return self._pair.open[1 - self._end]

    def _transmit(self, data: bytes) -> bool:
        if not self._pair.open[1 - self._end]:
            return False
        self._pair.inbox[1 - self._end].put(data)
        return True

    def _receive(self, timeout_s: float) -> list[bytes]:
        return self._pair.inbox[self._end].take(timeout_s, MAX_CHUNKS_PER_RECV)

    def _close(self) -> None:
        with _loopbacks_lock:
            self._pair.open[self._end] = False
            if not any(self._pair.open) and _loopbacks.get(self._name) is self._pair:
                del _loopbacks[self._name]  # both ends closed: the name can be used again
                for inbox in self._pair.inbox:
                    inbox.close()


# --- URL dispatch ----------------------------------------------------------------------------
def parse_host_port(rest: str, url: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"{url}: expected HOST:PORT")
    try:
        port_i = int(port)
    except ValueError:
        raise LinkError(f"{url}: port {port!r} is not a number") from None
    if not 0 <= port_i <= 65535:
        raise LinkError(f"{url}: port {port_i} out of range")
    return host, port_i


def open_link(url: str, **kw) -> Link:
    """Open a link from a connection string (see the module docstring).

    A prefix faults(key=value,...)+ injects faults into what the link sends (protocol/faults.py).

    Keyword arguments common to all: source_system, source_component (ids used by pack/
    send_messages), peer_timeout_s. Transport-specific ones are passed on (zenoh: role,
    pub_key, sub_key, mode, multicast_scouting, listen, connect, config_file, session, express;
    tcp: connect_timeout_s, reconnect_interval_s, send_timeout_s).
    """
    from protocol.faults import FaultInjector, split_fault_prefix

    try:
        faults, url = split_fault_prefix(url)
    except ValueError as e:
        raise LinkError(str(e)) from None
    link = _open_transport(url, **kw)
    if faults is not None:
        FaultInjector(link, faults)
    return link


def _open_transport(url: str, **kw) -> Link:
    if url.startswith("zenoh/"):
        from protocol.link_zenoh import ZenohLink

        return ZenohLink.from_url(url, **kw)
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise LinkError(f"unknown link URL {url!r} (zenoh/..., udpin:, udpout:, tcpin:, tcp:, loopback:)")
    if scheme == "loopback":
        if not rest:
            raise LinkError(f"{url}: expected loopback:NAME")
        return LoopbackLink(url, rest, **kw)
    if scheme in ("udpin", "udpout", "udp", "tcpin", "tcp"):
        from protocol import link_socket

        host, port = parse_host_port(rest, url)
        if scheme in ("udpin", "udp"):  # pymavlink reads a bare "udp:" as udpin
            return link_socket.UdpLink(url, host, port, listen=True, **kw)
        if scheme == "udpout":
            return link_socket.UdpLink(url, host, port, listen=False, **kw)
        if scheme == "tcpin":
            return link_socket.TcpServerLink(url, host, port, **kw)
        return link_socket.TcpClientLink(url, host, port, **kw)
    raise LinkError(f"unknown link scheme {scheme!r} in {url!r}")
