"""A tlog as the ground station's offline commands read it (plot, export): its records, the
vehicle's system id, and a clear BadFile for what is not a readable tlog.

protocol.tlog.read_tlog does the record framing and decoding (vamex dialect); this adds the
operator's view: a missing or unreadable file, a file with no MAVLink record in it, a record cut
off at the end (reported, the complete records before it are kept), and which system is the
vehicle (the one that sent most of the given message types, unless one is asked for).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from protocol.frames import RxCounters
from protocol.tlog import read_tlog

from groundstation.errors import BadFile


@dataclass
class TlogRecords:
    path: Path
    records: list            # (timestamp_us, message) of every good record, in file order
    system: int | None       # the vehicle's system id
    types: Counter           # message type -> count, every system
    counters: RxCounters     # what read_tlog skipped (corrupt frames, a cut-off last record)

    @property
    def truncated(self) -> bool:
        """The file ends inside a record (a recorder killed mid-write, a copy cut short)."""
        return self.counters.rx_truncated > 0

    def vehicle_messages(self):
        """(timestamp_us, message) of the vehicle's system only."""
        return [(t, m) for t, m in self.records if m.get_srcSystem() == self.system]


def load_tlog(path: str | Path, vehicle_types, system: int | None = None) -> TlogRecords:
    """Every good record of the tlog at path; BadFile if there is none or the file cannot be read.
    The vehicle is `system`, or else the system that sent most messages of `vehicle_types`."""
    path = Path(path)
    if not path.is_file():
        raise BadFile(f"{path}: no such file")
    counters = RxCounters()
    try:
        records = list(read_tlog(path, counters))
    except OSError as exc:
        raise BadFile(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not records:
        raise BadFile(f"{path}: not a tlog, or no MAVLink records in it "
                      f"({counters.rx_bad_bytes} bytes not understood)")
    types = Counter(m.get_type() for _, m in records)
    if system is None:
        srcs = Counter(m.get_srcSystem() for _, m in records if m.get_type() in vehicle_types)
        system = srcs.most_common(1)[0][0] if srcs else None
    return TlogRecords(path, records, system, types, counters)
