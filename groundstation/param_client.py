"""The MAVLink parameter protocol, ground-station side, and QGC parameter files.

Protocol (mavlink.io "Parameter Protocol"):

list  PARAM_REQUEST_LIST -> the vehicle streams PARAM_VALUE (param_index, param_count); indices
      still missing when the stream goes quiet are requested one by one with PARAM_REQUEST_READ
      (by index), as QGroundControl does.
get   PARAM_REQUEST_READ (by name, index -1) -> PARAM_VALUE (resent on timeout).
set   PARAM_SET -> PARAM_VALUE with the value now in force (resent on timeout). The set is
      verified: a vehicle that refuses a value answers with the old one, and that is an error.
      PARAM_ERROR (newer autopilots) is reported in words.

Values travel in a float field. Integer parameters are encoded as the autopilot says in
AUTOPILOT_VERSION.capabilities: MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE (PX4: the integer's
bytes in the float's place) or ..._PARAM_ENCODE_C_CAST (ArduPilot: a numeric cast). Without
AUTOPILOT_VERSION a PX4 autopilot is taken as byte-wise, any other as C-cast.

File format (QGroundControl "Save to file"): '#' comment lines, then one parameter per line,
tab-separated: vehicle-id, component-id, name, value, MAV_PARAM_TYPE.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from protocol import mavlink_vamex as mv

from groundstation.connection import Connection
from groundstation.errors import BadFile, NoAnswer, Rejected
from groundstation.results import param_error_words

PARAM_TIMEOUT_S = 1.0
PARAM_RETRIES = 3
LIST_QUIET_S = 1.0  # the PARAM_VALUE stream counts as finished after this long without one
PARAM_ID_LEN = 16

ENCODE_BYTEWISE = "bytewise"
ENCODE_C_CAST = "c-cast"

# MAV_PARAM_TYPE -> (struct format, name)
_INT_TYPES = {
    mv.MAV_PARAM_TYPE_UINT8: "<B",
    mv.MAV_PARAM_TYPE_INT8: "<b",
    mv.MAV_PARAM_TYPE_UINT16: "<H",
    mv.MAV_PARAM_TYPE_INT16: "<h",
    mv.MAV_PARAM_TYPE_UINT32: "<I",
    mv.MAV_PARAM_TYPE_INT32: "<i",
}
FLOAT_TYPES = {mv.MAV_PARAM_TYPE_REAL32}
TYPE_NAMES = {k: v.name.replace("MAV_PARAM_TYPE_", "") for k, v in mv.enums["MAV_PARAM_TYPE"].items()
              if k != mv.MAV_PARAM_TYPE_ENUM_END}


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(v)))[0]


def int_range(ptype: int) -> tuple[int, int]:
    fmt = _INT_TYPES[ptype]
    bits = struct.calcsize(fmt) * 8
    if fmt[1].isupper():
        return 0, 2**bits - 1
    return -(2 ** (bits - 1)), 2 ** (bits - 1) - 1


def encode_value(value: float | int, ptype: int, encoding: str) -> float:
    """The float carried in PARAM_SET.param_value for a parameter of type ptype."""
    if ptype in FLOAT_TYPES:
        return f32(value)
    if ptype not in _INT_TYPES:
        raise ValueError(f"parameter type {TYPE_NAMES.get(ptype, ptype)} is not supported")
    iv = int(value)
    lo, hi = int_range(ptype)
    if not lo <= iv <= hi:
        raise ValueError(f"{iv} is outside {TYPE_NAMES[ptype]} ({lo}..{hi})")
    if encoding == ENCODE_C_CAST:
        return float(iv)
    raw = struct.pack(_INT_TYPES[ptype], iv).ljust(4, b"\x00")
    return struct.unpack("<f", raw)[0]


def decode_value(param_value: float, ptype: int, encoding: str) -> float | int:
    if ptype in FLOAT_TYPES or ptype not in _INT_TYPES:
        return float(param_value)
    if encoding == ENCODE_C_CAST:
        return int(round(param_value)) if math.isfinite(param_value) else 0
    raw = struct.pack("<f", param_value)[: struct.calcsize(_INT_TYPES[ptype])]
    return struct.unpack(_INT_TYPES[ptype], raw)[0]


def format_value(value: float | int, ptype: int) -> str:
    """Value text as QGC writes it (ints plain, floats with 18 significant digits)."""
    if ptype in FLOAT_TYPES:
        return format(float(value), ".18g")
    return str(int(value))


def short_value(value: float | int, ptype: int) -> str:
    """Value text for people: the shortest text that names the float32 value."""
    if ptype not in FLOAT_TYPES:
        return str(int(value))
    for digits in range(6, 10):
        s = format(float(value), f".{digits}g")
        if f32(float(s)) == f32(value):
            return s
    return repr(float(value))


def _param_id(msg) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", errors="replace")
    return pid.split("\x00", 1)[0]


def check_name(name: str) -> bytes:
    try:
        raw = name.encode("ascii")
    except UnicodeEncodeError:
        raise ValueError(f"parameter name {name!r} is not ASCII") from None
    if not raw or len(raw) > PARAM_ID_LEN:
        raise ValueError(f"parameter name {name!r} must have 1..{PARAM_ID_LEN} characters")
    return raw


@dataclass(frozen=True)
class Param:
    name: str
    value: float | int
    type: int
    index: int = -1
    count: int = 0
    component: int = 1

    @property
    def type_name(self) -> str:
        return TYPE_NAMES.get(self.type, str(self.type))

    def text(self) -> str:
        return short_value(self.value, self.type)


class ParamClient:
    def __init__(self, conn: Connection, *, timeout_s: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES,
                 encoding: str | None = None) -> None:
        self.conn = conn
        self.timeout_s = timeout_s
        self.retries = retries
        self._encoding = encoding
        self.cache: dict[str, Param] = {}
        self.resends = 0

    # --- encoding ----------------------------------------------------------------------------
    @property
    def encoding(self) -> str:
        if self._encoding is None:
            self._encoding = self._detect_encoding()
        return self._encoding

    def _detect_encoding(self) -> str:
        from groundstation.command_client import CommandClient

        av = self.conn.autopilot_version
        if av is None:
            try:
                av = CommandClient(self.conn, retries=1).fetch("AUTOPILOT_VERSION", timeout_s=1.0)
            except (NoAnswer, Rejected):
                av = None
        if av is not None:
            caps = av.capabilities
            if caps & mv.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE:
                return ENCODE_BYTEWISE
            if caps & mv.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST:
                return ENCODE_C_CAST
        hb = self.conn.heartbeat
        if hb is not None and hb.autopilot == mv.MAV_AUTOPILOT_PX4:
            return ENCODE_BYTEWISE
        return ENCODE_C_CAST

    def _to_param(self, m) -> Param:
        # decoding an integer needs the encoding; a float parameter does not (no query needed)
        enc = ENCODE_C_CAST if m.param_type in FLOAT_TYPES else self.encoding
        p = Param(_param_id(m), decode_value(m.param_value, m.param_type, enc), m.param_type,
                  m.param_index, m.param_count, m.get_srcComponent())
        self.cache[p.name] = p
        return p

    def _per_try(self) -> float:
        return min(self.timeout_s, self.conn.timeout_s)

    # --- list --------------------------------------------------------------------------------
    def list(self, progress=None) -> dict[str, Param]:
        """All parameters, in index order."""
        conn = self.conn
        ts, tc = conn.target
        self.resends = 0
        by_index: dict[int, object] = {}
        count = None
        req = mv.MAVLink_param_request_list_message(ts, tc)
        conn.send(req)
        attempts = 0
        while True:
            m = conn.wait_type("PARAM_VALUE", LIST_QUIET_S if count is not None else self._per_try())
            if m is None:
                if count is None:
                    if attempts >= self.retries:
                        raise NoAnswer(f"no PARAM_VALUE from vehicle {conn.vehicle_id} after "
                                       f"{self.retries} resends of PARAM_REQUEST_LIST")
                    attempts += 1
                    self.resends += 1
                    conn.send(req)
                    continue
                break
            count = m.param_count
            if 0 <= m.param_index < count:
                by_index[m.param_index] = m
                if progress:
                    progress(len(by_index), count)
            if len(by_index) >= count:
                break
        for idx in range(count):
            if idx in by_index:
                continue
            m = self._request(lambda: mv.MAVLink_param_request_read_message(ts, tc, b"", idx),
                              lambda m: m.param_index == idx, f"parameter index {idx}")
            by_index[idx] = m
            if progress:
                progress(len(by_index), count)
        out = {}
        for idx in sorted(by_index):
            p = self._to_param(by_index[idx])
            out[p.name] = p
        return out

    def _request(self, make_msg, matches, what: str):
        """Send make_msg() until a matching PARAM_VALUE (or a PARAM_ERROR) comes back."""
        conn = self.conn
        for attempt in range(self.retries + 1):
            if attempt:
                self.resends += 1
            conn.send(make_msg())
            m = conn.wait_for(lambda m: (m.get_type() == "PARAM_VALUE" and matches(m))
                              or (m.get_type() == "PARAM_ERROR" and matches(m)), self._per_try())
            if m is not None:
                if m.get_type() == "PARAM_ERROR":
                    raise Rejected(f"vehicle {conn.vehicle_id}: {what}: {param_error_words(m.error)}")
                return m
        raise NoAnswer(f"no PARAM_VALUE for {what} from vehicle {conn.vehicle_id} after {self.retries} "
                       f"resends (does it exist? 'vamex-gcs param list' shows the names)")

    # --- get / set ---------------------------------------------------------------------------
    def get(self, name: str) -> Param:
        raw = check_name(name)
        ts, tc = self.conn.target
        self.resends = 0
        m = self._request(lambda: mv.MAVLink_param_request_read_message(ts, tc, raw, -1),
                          lambda m: _param_id(m) == name, name)
        return self._to_param(m)

    def set(self, name: str, value: float | int) -> Param:
        """Set and verify; returns the parameter as the vehicle now reports it."""
        raw = check_name(name)
        current = self.cache.get(name) or self.get(name)
        ptype = current.type
        if ptype not in FLOAT_TYPES:
            if isinstance(value, float) and not float(value).is_integer():
                raise Rejected(f"{name} is an integer parameter ({current.type_name}): {value!r} is not an integer")
            value = int(value)
        elif not math.isfinite(float(value)):
            raise Rejected(f"{name}: {value!r} is not a finite number")
        try:
            wire = encode_value(value, ptype, self.encoding)
        except ValueError as exc:
            raise Rejected(f"{name}: {exc}") from None
        ts, tc = self.conn.target
        self.resends = 0
        m = self._request(lambda: mv.MAVLink_param_set_message(ts, tc, raw, wire, ptype),
                          lambda m: _param_id(m) == name, name)
        got = self._to_param(m)
        want = f32(value) if ptype in FLOAT_TYPES else int(value)
        if got.value != want:
            raise Rejected(f"vehicle {self.conn.vehicle_id} kept {name} = {got.text()} (asked for "
                           f"{short_value(want, ptype)}): the value was refused")
        return got


# --- QGC parameter files ---------------------------------------------------------------------
@dataclass(frozen=True)
class FileParam:
    vehicle_id: int
    component_id: int
    name: str
    value: float | int
    type: int
    line: int


def param_file_text(params: Iterable[Param], vehicle_id: int, *, stack: str = "PX4 Pro",
                    vehicle: str = "Multi-Rotor") -> str:
    lines = [f"# Onboard parameters for Vehicle {vehicle_id}", "#", f"# Stack: {stack}",
             f"# Vehicle: {vehicle}", "#", "# Vehicle-Id Component-Id Name Value Type"]
    for p in params:
        lines.append("\t".join([str(vehicle_id), str(p.component), p.name, format_value(p.value, p.type),
                                str(p.type)]))
    return "\n".join(lines) + "\n"


def save_param_file(path: str | Path, params: Iterable[Param], vehicle_id: int) -> None:
    Path(path).write_text(param_file_text(params, vehicle_id), encoding="utf-8")


def load_param_file(path: str | Path) -> list[FileParam]:
    """Parse a QGC parameter file; BadFile names the file, the line and the fault."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise BadFile(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise BadFile(f"{path}: not a text file (not UTF-8)") from None
    out: list[FileParam] = []
    seen: dict[str, int] = {}
    for lineno, row in enumerate(text.splitlines(), start=1):
        row = row.strip()
        if not row or row.startswith("#"):
            continue
        f = row.split("\t") if "\t" in row else row.split()
        f = [x.strip() for x in f if x.strip() != ""]
        where = f"{path}: line {lineno}"
        if len(f) != 5:
            raise BadFile(f"{where}: has {len(f)} fields, expected 5 (vehicle-id component-id name value type)")
        try:
            vid, cid, ptype = int(f[0]), int(f[1]), int(f[4])
        except ValueError:
            raise BadFile(f"{where}: vehicle-id, component-id and type must be integers") from None
        name = f[2]
        try:
            check_name(name)
        except ValueError as exc:
            raise BadFile(f"{where}: {exc}") from None
        if ptype not in FLOAT_TYPES and ptype not in _INT_TYPES:
            raise BadFile(f"{where}: {name}: unsupported type {ptype} (supported: "
                          + ", ".join(f"{t} {TYPE_NAMES[t]}" for t in sorted(set(_INT_TYPES) | FLOAT_TYPES)) + ")")
        try:
            fv = float(f[3])
        except ValueError:
            raise BadFile(f"{where}: {name}: value {f[3]!r} is not a number") from None
        if not math.isfinite(fv):
            raise BadFile(f"{where}: {name}: value {f[3]!r} is not finite")
        if ptype in FLOAT_TYPES:
            value: float | int = f32(fv)
        else:
            if not fv.is_integer():
                raise BadFile(f"{where}: {name}: value {f[3]!r} is not an integer ({TYPE_NAMES[ptype]})")
            value = int(fv)
            lo, hi = int_range(ptype)
            if not lo <= value <= hi:
                raise BadFile(f"{where}: {name}: value {value} is outside {TYPE_NAMES[ptype]} ({lo}..{hi})")
        if name in seen:
            raise BadFile(f"{where}: {name} appears twice (first on line {seen[name]})")
        seen[name] = lineno
        out.append(FileParam(vid, cid, name, value, ptype, lineno))
    if not out:
        raise BadFile(f"{path}: no parameters in the file")
    return out
