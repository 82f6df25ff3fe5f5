"""MAVLink 2 message signing (mavlink.io, "Message Signing"): key files, timestamps, verification.

    key = load_key("gcs.key")                        # KeyFileError with the reason
    signer = Signer(key)                             # one per process; may serve several links
    link.enable_signing(signer, link_id=0, accept_unsigned=READS.__contains__)

A signed frame has incompat flag 0x01 and 13 more bytes: link id (1), timestamp (6, little
endian, 10 us units since 2015-01-01 00:00 UTC) and signature (6) = the first 6 bytes of
SHA-256(secret key + header + payload + CRC + link id + timestamp).

Outgoing frames are signed by pymavlink's packer (``MAVLink_message.sign_packet``); this module
gives it the timestamp of each frame (``Signer.next_timestamp``: the wall clock, but always one
more than the last one sent or accepted, so several frames in one 10 us tick still increase).

Incoming frames are checked here, not by pymavlink's ``decode``: with a key set, that raises the
same MAVError for an unsigned, a forged and a replayed frame as for a corrupt one (so a parser
cannot count them apart), and it records a stream's timestamp *before* comparing the signature,
so one forged frame with a far-future timestamp would lock the real sender out. Here the
signature is compared first (in constant time) and only a correctly signed frame moves its
stream's timestamp on. Streams are (link id, system id, component id) of the sender; a frame
whose timestamp is not newer than the last accepted one of its stream is a replay, and the first
frame of a new stream may be at most one minute older than our own clock (the spec's rule).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

KEY_LEN = 32
SIGNATURE_LEN = 13  # link id + timestamp + signature
IFLAG_SIGNED = 0x01
EPOCH_2015_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  # timestamp unit: 10 us
NEW_STREAM_MAX_AGE = 60 * TICKS_PER_S  # the spec: a new stream may start at most 1 minute behind us

# verdicts of verify_frame
OK = "ok"
UNSIGNED = "unsigned"
BAD_SIGNATURE = "bad_signature"
REPLAYED = "replayed"  # timestamp not newer than its stream's last (or too old for a new stream)


class KeyFileError(ValueError):
    """A key file is missing, malformed or readable by others (the message says which and how to fix it)."""


# --- timestamps and verification (pure) ------------------------------------------------------------
def timestamp_from_unix(unix_s: float) -> int:
    """Signing timestamp (10 us units since 2015-01-01 UTC) of a Unix time."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S))


def signature(key: bytes, signed_part: bytes | bytearray) -> bytes:
    """The 6 signature bytes of a frame, whose bytes up to and including the timestamp are signed_part."""
    return hashlib.sha256(bytes(key) + bytes(signed_part)).digest()[:6]


def frame_stream(frame: bytes | bytearray) -> tuple[int, int, int] | None:
    """(link id, system id, component id) of a signed MAVLink 2 frame, None if it is not signed."""
    if len(frame) < 10 + 2 + SIGNATURE_LEN or frame[0] != 0xFD or not frame[2] & IFLAG_SIGNED:
        return None
    return frame[-SIGNATURE_LEN], frame[5], frame[6]


def frame_timestamp(frame: bytes | bytearray) -> int:
    """Timestamp of a signed frame."""
    return int.from_bytes(frame[-12:-6], "little")


def verify_frame(frame: bytes | bytearray, key: bytes, last_timestamps: Mapping[tuple, int], now: int) -> str:
    """Verdict on one whole frame (OK, UNSIGNED, BAD_SIGNATURE or REPLAYED); changes nothing.

    last_timestamps: the last accepted timestamp of each stream; now: our own timestamp (for the
    new-stream rule). The caller records the frame's timestamp when the verdict is OK.
    """
    stream = frame_stream(frame)
    if stream is None:
        return UNSIGNED
    if not hmac.compare_digest(signature(key, frame[:-6]), bytes(frame[-6:])):
        return BAD_SIGNATURE
    ts = frame_timestamp(frame)
    last = last_timestamps.get(stream)
    if last is None:
        return OK if ts + NEW_STREAM_MAX_AGE >= now else REPLAYED
    return OK if ts > last else REPLAYED


class Signer:
    """The signing state of one MAVLink endpoint: key, own timestamp, last timestamp per stream.

    Share one Signer between the links of a process: the stream table then spans them, so a frame
    captured on one link is refused when replayed into another.
    """

    def __init__(self, key: bytes, clock: Callable[[], float] = time.time) -> None:
        self.key = check_key(key)
        self._clock = clock
        self._timestamp = 0  # the last timestamp sent, or accepted if that was newer
        self.streams: dict[tuple[int, int, int], int] = {}

    def now(self) -> int:
        """Our timestamp without using it up: the wall clock, or later if we already were."""
        return max(timestamp_from_unix(self._clock()), self._timestamp)

    def next_timestamp(self) -> int:
        """The timestamp of the next frame sent: strictly increasing, near the wall clock."""
        self._timestamp = max(timestamp_from_unix(self._clock()), self._timestamp + 1)
        return self._timestamp

    def check(self, frame: bytes | bytearray) -> str:
        """verify_frame, and on OK record the frame's timestamp for its stream (and for our own clock)."""
        verdict = verify_frame(frame, self.key, self.streams, self.now())
        if verdict == OK:
            ts = frame_timestamp(frame)
            self.streams[frame_stream(frame)] = ts
            self._timestamp = max(self._timestamp, ts)  # the spec: follow a correctly signed newer clock
        return verdict


def accept_nothing(_msg_id: int) -> bool:
    return False


@dataclass
class LinkSigning:
    """What a link does with signatures: sign what it sends with link_id, check what it receives.

    accept_unsigned(msg_id) decides about an unsigned frame: True passes it on (marked unsigned),
    False drops and counts it. A frame with a wrong signature or a replayed timestamp is always
    dropped and counted (the spec: the accept-unsigned rule is for unsigned packets only).
    """

    signer: Signer
    link_id: int = 0
    accept_unsigned: Callable[[int], bool] = accept_nothing

    def __post_init__(self) -> None:
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"signing link id must be 0..255, got {self.link_id}")


# --- key files -------------------------------------------------------------------------------------
def check_key(key: bytes) -> bytes:
    key = bytes(key)
    if len(key) != KEY_LEN:
        raise KeyFileError(f"a signing key has {KEY_LEN} bytes, not {len(key)}")
    if not any(key):
        raise KeyFileError("an all-zero signing key is not allowed (MAVLink's SETUP_SIGNING uses it to switch signing off)")
    return key


def parse_key_text(text: str, name: str = "key file") -> bytes:
    """The key in a key file's text: 64 hexadecimal characters; '#' starts a comment, blank lines are ignored."""
    words = []
    for line in text.splitlines():
        words += line.split("#", 1)[0].split()
    if not words:
        raise KeyFileError(f"{name}: no key in it (expected one line of {2 * KEY_LEN} hexadecimal characters)")
    if len(words) > 1:
        raise KeyFileError(f"{name}: more than one word outside comments (expected one line of "
                           f"{2 * KEY_LEN} hexadecimal characters)")
    word = words[0]
    if len(word) != 2 * KEY_LEN:
        raise KeyFileError(f"{name}: the key has {len(word)} characters, expected {2 * KEY_LEN} hexadecimal "
                           f"characters ({KEY_LEN} bytes)")
    try:
        key = bytes.fromhex(word)
    except ValueError:
        raise KeyFileError(f"{name}: the key is not hexadecimal (0-9, a-f)") from None
    try:
        return check_key(key)
    except KeyFileError as exc:
        raise KeyFileError(f"{name}: {exc}") from None


def load_key(path: str | os.PathLike) -> bytes:
    """Read a key file; refuse one that group or others may read or write (like ssh with a private key)."""
    path = Path(path)
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"{path}: not a regular file")
        if os.name == "posix" and st.st_mode & 0o077:
            raise KeyFileError(f"{path}: group or others may access it (mode {stat.S_IMODE(st.st_mode):04o}); "
                               f"a signing key must be private: chmod 600 {path}")
        text = path.read_text(encoding="ascii", errors="replace")
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no such key file (create one with: vamex-gcs keygen {path})") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the key file: {exc.strerror or exc}") from None
    return parse_key_text(text, str(path))


def create_key(path: str | os.PathLike, *, overwrite: bool = False) -> bytes:
    """Write a new random key to path with mode 0600 and return it; KeyFileError if path exists (unless overwrite)."""
    path = Path(path)
    key = secrets.token_bytes(KEY_LEN)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{path}: exists; not overwritten (use --force to replace the key)") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot create the key file: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        if os.name == "posix":
            os.fchmod(f.fileno(), 0o600)  # also when an existing file is overwritten
        f.write("# MAVLink 2 signing key (vamex-gcs --key, vamex-fsw --gcs-key). Keep it secret.\n"
                f"# created {time.strftime('%Y-%m-%d %H:%M:%S %Z')}\n{key.hex()}\n")
    return key
