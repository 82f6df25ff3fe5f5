"""Foxglove outputs of a flight: an MCAP file from a tlog (`vamex-gcs export`) and the live
WebSocket server of `vamex-gcs monitor --foxglove` (foxglove-sdk's, protocol foxglove.websocket.v1).

Both log what groundstation/foxglove_scene.FlightScene makes of the vehicle's messages, on the
same channels (docs/groundstation.md, "Foxglove").
"""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import foxglove
from foxglove import channels as fc

from groundstation.errors import BadFile, GcsError
from groundstation.foxglove_scene import (
    DEFAULT_VEHICLE,
    INPUT_TYPES,
    JSON_SCHEMAS,
    TOPIC_SCENE,
    TOPIC_SETPOINT,
    TOPIC_TF,
    FlightScene,
    load_geometry,
)
from groundstation.tlog_file import load_tlog

DEFAULT_PORT = 8765          # Foxglove's default for a WebSocket connection


class Channels:
    """One channel per topic, in a foxglove.Context of its own (so that an MCAP writer or a
    server sees only these)."""

    def __init__(self, context: foxglove.Context) -> None:
        self.context = context
        self.by_topic = {
            TOPIC_TF: fc.FrameTransformChannel(TOPIC_TF, context=context),
            TOPIC_SCENE: fc.SceneUpdateChannel(TOPIC_SCENE, context=context),
            TOPIC_SETPOINT: fc.PoseInFrameChannel(TOPIC_SETPOINT, context=context),
        }
        for topic, (name, schema) in JSON_SCHEMAS.items():
            sch = foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            self.by_topic[topic] = foxglove.Channel(topic, schema=sch, message_encoding="json", context=context)
        self.counts: Counter = Counter()

    def log(self, outputs) -> None:
        for topic, t_ns, msg in outputs:
            self.by_topic[topic].log(msg, log_time=t_ns)
            self.counts[topic] += 1

    def close(self) -> None:
        for ch in self.by_topic.values():
            ch.close()


def export_tlog(tlog: str | Path, out: str | Path, vehicle_file: str | Path | None = None,
                system: int | None = None) -> dict:
    """Write the flight of a tlog as MCAP; returns what was written and what was skipped."""
    tl = load_tlog(tlog, INPUT_TYPES, system)
    if Path(out).exists() and Path(out).resolve() == tl.path.resolve():
        raise BadFile(f"{out}: is the tlog itself; name another file for the MCAP")
    msgs = [m for _, m in tl.vehicle_messages() if m.get_type() in INPUT_TYPES]
    if not any(m.get_type() in ("LOCAL_POSITION_NED", "ROPE_STATE") for m in msgs):
        found = ", ".join(f"{k} {v}" for k, v in tl.types.most_common(8))
        raise BadFile(f"{tl.path}: nothing to export: no LOCAL_POSITION_NED or ROPE_STATE from the vehicle "
                      f"(found: {found})")
    scales = [m.rpm_max for m in msgs if m.get_type() == "HIL_ACTUATOR_SCALE"
              and math.isfinite(m.rpm_max) and m.rpm_max > 0.0]
    # the log's last rotor scaling for the whole flight, as the plot takes it
    scene = FlightScene(load_geometry(vehicle_file or DEFAULT_VEHICLE), float(scales[-1]) if scales else None)
    out = Path(out)
    ctx = foxglove.Context()
    chans = Channels(ctx)
    try:
        writer = foxglove.open_mcap(out, allow_overwrite=True, context=ctx)
    except OSError as exc:
        raise BadFile(f"{out}: cannot write the MCAP file: {exc.strerror or exc}") from None
    first = last = None
    try:
        for m in msgs:
            outputs = scene.feed(m)
            if outputs:
                first = outputs[0][1] if first is None else first
                last = outputs[-1][1]
            chans.log(outputs)
    finally:
        writer.close()
        chans.close()
    c = tl.counters
    return {"records": len(tl.records), "system": tl.system, "messages": sum(chans.counts.values()),
            "topics": dict(sorted(chans.counts.items())), "span_s": (last - first) / 1e9 if first is not None else 0.0,
            "balloon_diameter_m": scene.geo.balloon_diameter_m, "geometry_from": scene.geo.source,
            "truncated": tl.truncated, "bad_frames": c.rx_bad_crc + c.rx_unknown, "bad_bytes": c.rx_bad_bytes}


class LiveServer:
    """The Foxglove WebSocket server of `monitor --foxglove`: feed() each vehicle message."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", vehicle_file: str | Path | None = None,
                 name: str = "vamex-gcs") -> None:
        self.scene = FlightScene(load_geometry(vehicle_file or DEFAULT_VEHICLE))
        self.host = host
        self.errors = 0
        self.context = foxglove.Context()
        self.channels = Channels(self.context)
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context)
        except Exception as exc:           # the SDK raises its own error types for a port in use
            self.channels.close()
            raise GcsError(f"cannot serve Foxglove on {host}:{port}: {exc}") from None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.server.port}"

    def feed(self, msg) -> None:
        """Called by the Connection for each vehicle message: a message the scene cannot take
        (a field out of its type's range) is counted, never stops the monitor."""
        try:
            self.channels.log(self.scene.feed(msg))
        except (ValueError, TypeError, OverflowError):
            self.errors += 1

    def close(self) -> None:
        self.server.stop()
        self.channels.close()
