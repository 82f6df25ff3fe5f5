"""UDP and TCP links with pymavlink's connection-string meanings (IPv4).

All sockets are non-blocking and every wait goes through select() with the caller's timeout,
so no call can hang on a peer that vanished; with a spin budget (Link.spin_s), a wait for an
answer polls first (protocol/wakeup.py: SpinWait). TCP_NODELAY is set on TCP connections: lockstep
sends one small burst per step and Nagle's algorithm would hold it back for an ACK.
"""

from __future__ import annotations

import select
import socket
import time

from protocol.links import MAX_CHUNKS_PER_RECV, Link, LinkError
from protocol.wakeup import signal_count, wait_readable

_MAX_DATAGRAM = 65535
_STREAM_READ = 65536


def _resolve(host: str, port: int, kind: int, url: str) -> tuple[str, int]:
    try:
        return socket.getaddrinfo(host, port, socket.AF_INET, kind)[0][4][:2]
    except socket.gaierror as exc:
        raise LinkError(f"{url}: cannot resolve {host!r}: {exc}") from None


class UdpLink(Link):
    """udpin (listen=True): bind HOST:PORT, reply to whoever sent the last datagram.
    udpout (listen=False): send to HOST:PORT from an ephemeral port and read replies there."""

    datagram = True

    def __init__(self, url: str, host: str, port: int, *, listen: bool, **kw) -> None:
        super().__init__(url, **kw)
        addr = _resolve(host, port, socket.SOCK_DGRAM, url)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._listen = listen
        if listen:
            try:
                self._sock.bind(addr)
            except OSError as exc:
                self._sock.close()
                raise LinkError(f"{url}: cannot bind {addr}: {exc}") from None
            self.peer_address: tuple[str, int] | None = None
        else:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)  # udpout to a broadcast address works
            self.peer_address = addr

    @property
    def local_address(self) -> tuple[str, int]:
        """Bound address (useful with port 0)."""
        return self._sock.getsockname()[:2]

    def ready(self) -> bool:
        return self.peer_address is not None

    def _transmit(self, data: bytes) -> bool:
        if self.peer_address is None:
            return False  # udpin has heard nobody yet: nowhere to reply to
        try:
            self._sock.sendto(data, self.peer_address)
            return True
        except OSError:  # buffer full, network unreachable, ICMP error reported late...
            return False

    def _receive(self, timeout_s: float) -> list[bytes]:
        chunks: list[bytes] = []
        try:
            if timeout_s > 0.0:
                self._spin.wait([self._sock], timeout_s)
            while len(chunks) < MAX_CHUNKS_PER_RECV:
                data, addr = self._sock.recvfrom(_MAX_DATAGRAM)
                if self._listen:
                    self.peer_address = addr[:2]
                chunks.append(data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            pass  # e.g. ECONNREFUSED from an earlier send: nothing to read now
        return chunks

    def _close(self) -> None:
        self._sock.close()


def _configure_stream(sock: socket.socket) -> None:
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.setblocking(False)


def _send_all(sock: socket.socket, data: bytes, timeout_s: float) -> bool:
    """Write all bytes within timeout_s; False on error or timeout (the stream is then unusable)."""
    view = memoryview(data)
    deadline = time.monotonic() + timeout_s
    try:
        while view:
            try:
                n = sock.send(view)
                view = view[n:]
            except BlockingIOError:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                select.select([], [sock], [], remaining)
        return True
    except OSError:  # EPIPE, ECONNRESET, ...
        return False


class _TcpLink(Link):
    """Shared stream handling of the TCP server and client."""

    datagram = False

    def __init__(self, url: str, *, send_timeout_s: float = 1.0, **kw) -> None:
        super().__init__(url, **kw)
        self.send_timeout_s = float(send_timeout_s)
        self._conn: socket.socket | None = None
        self._attached_at = 0.0
        self.peer_address: tuple[str, int] | None = None

    def _connected(self) -> bool:
        return self._conn is not None

    def _attach(self, conn: socket.socket, addr) -> None:
        self._drop()
        _configure_stream(conn)
        self._conn = conn
        self._attached_at = time.monotonic()
        self._last_rx = None
        self.peer_address = addr[:2]
        self._parser.reset()  # a half frame from the previous peer must not prefix the new stream
        self.stats.connects += 1

    def _drop(self) -> None:
        if self._conn is not None:
            try:
                self._conn.close()
            finally:
                self._conn = None
                self._last_rx = None
                self.stats.disconnects += 1

    def _read_conn(self) -> list[bytes]:
        """Read what is buffered on the connection without waiting; drop it on EOF or error."""
        chunks: list[bytes] = []
        while self._conn is not None and len(chunks) < MAX_CHUNKS_PER_RECV:
            try:
                data = self._conn.recv(_STREAM_READ)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop()
                break
            if not data:  # orderly shutdown by the peer
                self._drop()
                break
            chunks.append(data)
        return chunks

    def _transmit(self, data: bytes) -> bool:
        self._poll_peer()
        if self._conn is None:
            return False
        if _send_all(self._conn, data, self.send_timeout_s):
            return True
        self._drop()
        return False

    def ready(self) -> bool:
        self._poll_peer()
        return self._conn is not None

    def _poll_peer(self) -> None:
        """Accept or reconnect without waiting, if the transport wants to."""

    def _close(self) -> None:
        self._drop()


class TcpServerLink(_TcpLink):
    """tcpin:HOST:PORT. One client at a time. A new client is served when there is none, or when
    the current one has sent nothing valid for peer_timeout_s (a ground station that crashed
    leaves a half-open socket: its restart must not wait for TCP keepalive). While the current
    client is alive, newcomers are turned away (closed), so two clients cannot take turns."""

    def __init__(self, url: str, host: str, port: int, **kw) -> None:
        super().__init__(url, **kw)
        addr = _resolve(host, port, socket.SOCK_STREAM, url)
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        # a restarted process can bind again while old connections sit in TIME_WAIT
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind(addr)
            self._listener.listen(4)
        except OSError as exc:
            self._listener.close()
            raise LinkError(f"{url}: cannot listen on {addr}: {exc}") from None
        self._listener.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        return self._listener.getsockname()[:2]

    def _current_is_silent(self) -> bool:
        heard = self._last_rx if self._last_rx is not None else self._attached_at
        return time.monotonic() - heard >= self.peer_timeout_s

    def _poll_peer(self) -> None:
        while True:
            try:
                conn, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if self._conn is not None and not self._current_is_silent():
                conn.close()
                self.stats.rejected += 1
                continue
            self._attach(conn, addr)

    def _receive(self, timeout_s: float) -> list[bytes]:
        deadline = time.monotonic() + timeout_s
        signals = signal_count()
        while True:
            watch = [self._listener] if self._conn is None else [self._listener, self._conn]
            readable = self._spin.wait(watch, deadline - time.monotonic())
            if self._listener in readable:
                self._poll_peer()
            chunks = self._read_conn() if self._conn is not None else []
            if chunks or time.monotonic() >= deadline or signal_count() != signals:
                return chunks

    def _close(self) -> None:
        super()._close()
        self._listener.close()


class TcpClientLink(_TcpLink):
    """tcp:HOST:PORT. Tries to connect at open and, while disconnected, again at most every
    reconnect_interval_s from recv/send/ready; a missing server is a state, not an exception."""

    def __init__(
        self,
        url: str,
        host: str,
        port: int,
        *,
        connect_timeout_s: float = 1.0,
        reconnect_interval_s: float = 0.5,
        **kw,
    ) -> None:
        super().__init__(url, **kw)
        self._addr = _resolve(host, port, socket.SOCK_STREAM, url)
        self.connect_timeout_s = float(connect_timeout_s)
        self.reconnect_interval_s = float(reconnect_interval_s)
        self._next_attempt = 0.0
        self._try_connect(self.connect_timeout_s)

    def _try_connect(self, timeout_s: float) -> None:
        now = time.monotonic()
        if self._conn is not None or now < self._next_attempt:
            return
        self._next_attempt = now + self.reconnect_interval_s
        try:
            conn = socket.create_connection(self._addr, timeout=max(0.01, timeout_s))
        except OSError:
            return
        self._attach(conn, self._addr)

    def _poll_peer(self) -> None:
        # connecting to a remote host may take up to connect_timeout_s; only when one is due
        self._try_connect(self.connect_timeout_s)

    def _receive(self, timeout_s: float) -> list[bytes]:
        deadline = time.monotonic() + timeout_s
        signals = signal_count()
        while True:
            if self._conn is None:
                self._try_connect(min(self.connect_timeout_s, max(0.0, deadline - time.monotonic())))
            if self._conn is None:
                # wait for the next attempt or the deadline, whichever is first
                pause = min(self._next_attempt, deadline) - time.monotonic()
                if pause > 0.0:
                    wait_readable([], pause)
                if time.monotonic() >= deadline or signal_count() != signals:
                    return []
                continue
            self._spin.wait([self._conn], deadline - time.monotonic())
            chunks = self._read_conn()
            if chunks or time.monotonic() >= deadline or signal_count() != signals:
                return chunks
