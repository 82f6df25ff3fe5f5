"""Telemetry logs (.tlog) as MAVProxy and QGroundControl write them.

A tlog is a sequence of records: an 8-byte big-endian timestamp in microseconds (wall clock
since the Unix epoch, or a given time such as the simulated time_usec), then one raw MAVLink
frame. pymavlink reads it with ``mavutil.mavlink_connection("flight.tlog")``.

The writer hands each record to the OS in a single write() on an unbuffered file: nothing waits
in a user-space buffer, so a process killed with SIGKILL loses no record it already wrote
(only a power failure, which needs fsync, could).
"""

from __future__ import annotations

import struct
import sys
import time
from pathlib import Path
from typing import Iterator

from protocol import mavlink_vamex
from protocol.frames import MAGIC_V1, MAGIC_V2, FrameParser, RxCounters, frame_length, split_frames

_TS = struct.Struct(">Q")


def wall_clock_us() -> int:
    return time.time_ns() // 1000


class TlogWriter:
    """Append records to a tlog; each write_* call is on disk (in the OS) when it returns."""

    def __init__(self, path: str | Path, append: bool = False) -> None:
        self.path = Path(path)
        self._f = open(self.path, "ab" if append else "wb", buffering=0)
        self.records = 0

    def write_frame(self, frame: bytes | bytearray, timestamp_us: int | None = None) -> None:
        """One record: timestamp (default: wall clock now) then the frame bytes."""
        ts = wall_clock_us() if timestamp_us is None else int(timestamp_us)
        record = memoryview(_TS.pack(ts) + bytes(frame))
        while record:  # a raw file may write less than asked; finish the record
            record = record[self._f.write(record) :]
        self.records += 1

    def write(self, data: bytes | bytearray, timestamp_us: int | None = None) -> None:
        """Log what one send() carried: one record per frame, all with the same timestamp."""
        ts = wall_clock_us() if timestamp_us is None else int(timestamp_us)
        for frame in split_frames(data):
            self.write_frame(frame, ts)

    def write_message(self, msg, timestamp_us: int | None = None) -> None:
        """Log a packed or received pymavlink message (its raw frame bytes)."""
        self.write_frame(msg.get_msgbuf(), timestamp_us)

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_tlog(path: str | Path, counters: RxCounters | None = None) -> Iterator[tuple[int, object]]:
    """Yield (timestamp_us, message) for each good record, decoded with the vamex dialect.

    Corrupt records are skipped and counted in ``counters``; a record cut off at the end of the
    file (the writer was killed mid-write) ends the iteration quietly.
    """
    counters = counters if counters is not None else RxCounters()
    parser = FrameParser(mavlink_vamex.MAVLink(None), counters)
    data = Path(path).read_bytes()
    i = 0
    while len(data) - i >= _TS.size + 3:
        (ts,) = _TS.unpack_from(data, i)
        j = i + _TS.size
        if data[j] not in (MAGIC_V2, MAGIC_V1):
            # framing lost: no way to tell a timestamp from payload; stop rather than guess
            counters.rx_bad_bytes += len(data) - i
            return
        n = frame_length(data, j)
        if n is None or j + n > len(data):
            counters.rx_truncated += 1
            return
        for msg in parser.feed(data[j : j + n], end_of_datagram=True):
            yield ts, msg
        i = j + n
    if i < len(data):
        counters.rx_truncated += 1


def use_with_pymavlink() -> None:
    """Make ``mavutil.mavlink_connection(path, dialect="vamex")`` use protocol.mavlink_vamex.

    pymavlink only loads dialects from its own package (pymavlink.dialects.v10/v20), so this
    registers ours under both names (it is a MAVLink 2 module that also parses MAVLink 1).
    Without it pymavlink still reads every common message of our tlogs and shows ROPE_STATE
    as UNKNOWN_61000.
    """
    import pymavlink.dialects.v10 as v10
    import pymavlink.dialects.v20 as v20

    for pkg in (v10, v20):
        sys.modules[f"{pkg.__name__}.vamex"] = mavlink_vamex
        setattr(pkg, "vamex", mavlink_vamex)
