"""Foxglove (issue 13, item 5): `vamex-gcs export FLIGHT.tlog FLIGHT.mcap` read back with the mcap
library (schemas, message counts, monotonic log times, values equal to the tlog's), its refusals of
bad input, and `vamex-gcs monitor --foxglove PORT` spoken to by a WebSocket client of Foxglove's
WebSocket protocol (offered as the Foxglove app does: foxglove.sdk.v1, the name foxglove-sdk's
server gives foxglove.websocket.v1, and the old name; docs/groundstation.md, "Foxglove")."""
import base64
import json
import math
import socket
import struct
import subprocess
import time
from collections import Counter, defaultdict

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from websockets.sync.client import connect

from groundstation.errors import BadFile
from groundstation.foxglove_out import export_tlog
from groundstation.foxglove_scene import load_geometry
from protocol import mavlink_vamex as mav
from protocol.rotation import quat_from_euler
from protocol.tlog import TlogWriter, read_tlog
from sitl.processes import free_port

from test_gcs_support import ENV, GCS, ROOT, mock_vehicle_process, new_bus, run_gcs

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
SCHEMAS = {"/tf": ("foxglove.FrameTransform", "protobuf"), "/scene": ("foxglove.SceneUpdate", "protobuf"),
           "/setpoint": ("foxglove.PoseInFrame", "protobuf"), "/rope": ("vamex.Rope", "jsonschema"),
           "/tracking_error": ("vamex.TrackingError", "jsonschema"), "/rotors": ("vamex.Rotors", "jsonschema")}


def read_mcap(path):
    """[(topic, log_time, decoded)] in file order, {topic: (schema name, encoding)}, summary counts."""
    out = []
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = r.get_summary()
        schemas = {ch.topic: (summary.schemas[ch.schema_id].name, summary.schemas[ch.schema_id].encoding)
                   for ch in summary.channels.values()}
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        for schema, channel, message in r.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                dec = json.loads(message.data)
            else:
                dec = DecoderFactory().decoder_for(channel.message_encoding, schema)(message.data)
            out.append((channel.topic, message.log_time, dec))
    return out, schemas, counts


def vehicle_messages(tlog):
    return [m for _, m in read_tlog(tlog) if m.get_srcSystem() == 1]


@pytest.fixture(scope="module")
def exported(hop_tlog, tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap") / "hop.mcap"
    r = run_gcs("export", hop_tlog, out)
    assert r.returncode == 0, r.output
    return out, r


def test_export_has_foxglove_schemas_counts_and_monotonic_times(exported, hop_tlog):
    out, r = exported
    msgs, schemas, counts = read_mcap(out)
    assert schemas == SCHEMAS
    got = Counter(t for t, _, _ in msgs)
    assert got == Counter(counts)
    vm = vehicle_messages(hop_tlog)
    n = Counter(m.get_type() for m in vm)
    assert got["/rope"] == got["/scene"] == n["ROPE_STATE"] > 200
    assert got["/tf"] == 3 * n["LOCAL_POSITION_NED"]       # world->ned, ned->vehicle, vehicle->body
    assert got["/setpoint"] == n["POSITION_TARGET_LOCAL_NED"] and got["/rotors"] == n["ACTUATOR_OUTPUT_STATUS"]
    assert 0 < got["/tracking_error"] <= got["/setpoint"]
    times = [t for _, t, _ in msgs]
    assert times == sorted(times)
    assert f"messages: {len(msgs)}" in r.stdout


def test_export_values_are_the_tlogs(exported, hop_tlog):
    out, _ = exported
    msgs, _, _ = read_mcap(out)
    by = defaultdict(list)
    for topic, t, dec in msgs:
        by[topic].append((t, dec))
    vm = vehicle_messages(hop_tlog)
    ropes = [m for m in vm if m.get_type() == "ROPE_STATE"]
    # the plot topic: ROPE_STATE's gamma, chi in degrees, tension, length; log time = its time_usec
    for (t, d), m in zip(by["/rope"], ropes, strict=True):
        assert t == m.time_usec * 1000
        assert (d["gamma_deg"], d["chi_deg"], d["tension_n"], d["length_m"]) == \
            (math.degrees(m.gamma), math.degrees(m.chi), m.tension, m.length)
    # the balloon: a sphere of the vehicle file's volume at r^RQ in the vehicle frame, the rope to it
    diameter = load_geometry().balloon_diameter_m
    assert abs(math.pi / 6 * diameter ** 3 - 5.51) < 1e-9
    for (t, scene), m in zip(by["/scene"], ropes, strict=True):
        ent = {e.id: e for e in scene.entities}
        assert set(ent) == {"hexrotor", "balloon", "rope"}
        s = ent["balloon"].spheres[0]
        assert ent["balloon"].frame_id == "vehicle" and ent["hexrotor"].frame_id == "body"
        assert (s.pose.position.x, s.pose.position.y, s.pose.position.z) == (m.x, m.y, m.z)
        assert s.size.x == s.size.y == s.size.z == diameter
        p = ent["rope"].lines[0].points
        assert (p[0].x, p[0].y, p[0].z, p[1].x, p[1].y, p[1].z) == (0.0, 0.0, 0.0, m.x, m.y, m.z)
        assert len(ent["hexrotor"].cylinders) == 6
    # the pose: ned -> vehicle is LOCAL_POSITION_NED, vehicle -> body the ATTITUDE before it
    pos = [m for m in vm if m.get_type() == "LOCAL_POSITION_NED"]
    tf = by["/tf"]
    att = None
    k = 0
    for m in vm:
        if m.get_type() == "ATTITUDE":
            att = quat_from_euler(m.roll, m.pitch, m.yaw)
        elif m.get_type() == "LOCAL_POSITION_NED":
            (_, w), (t, v), (_, b) = tf[3 * k:3 * k + 3]
            k += 1
            assert (w.parent_frame_id, w.child_frame_id, v.child_frame_id, b.child_frame_id) == \
                ("world", "ned", "vehicle", "body")
            assert (w.rotation.w, w.rotation.x, w.rotation.y, w.rotation.z) == (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)
            assert t == m.time_boot_ms * 1_000_000
            assert (v.translation.x, v.translation.y, v.translation.z) == (m.x, m.y, m.z)
            assert (b.rotation.w, b.rotation.x, b.rotation.y, b.rotation.z) == tuple(att)
    assert k == len(pos)
    # the setpoint and the tracking error r_c - r^R of the same time_boot_ms
    last_pos = {}
    errors = []
    for m in vm:
        if m.get_type() == "LOCAL_POSITION_NED":
            last_pos = {m.time_boot_ms: (m.x, m.y, m.z)}
        elif m.get_type() == "POSITION_TARGET_LOCAL_NED" and m.time_boot_ms in last_pos:
            r = last_pos[m.time_boot_ms]
            errors.append((m.x - r[0], m.y - r[1], m.z - r[2]))
    targets = [m for m in vm if m.get_type() == "POSITION_TARGET_LOCAL_NED"]
    for (_, sp), m in zip(by["/setpoint"], targets, strict=True):
        assert sp.frame_id == "ned" and (sp.pose.position.x, sp.pose.position.y, sp.pose.position.z) == (m.x, m.y, m.z)
    assert [(d["e_n_m"], d["e_e_m"], d["e_d_m"]) for _, d in by["/tracking_error"]] == errors
    assert 0.0 < max(d["norm_m"] for _, d in by["/tracking_error"]) < 0.4     # the hop tracks within 0.4 m
    # rotor speeds in rpm through the log's HIL_ACTUATOR_SCALE (every 5 s: known for the whole file)
    rotors = [d for _, d in by["/rotors"]]
    aos = [m for m in vm if m.get_type() == "ACTUATOR_OUTPUT_STATUS"]
    for d, m in zip(rotors, aos, strict=True):
        assert d["fraction"] == [math.sqrt(c) for c in m.actuator[:6]]
        assert d["rpm"] == [6000.0 * f for f in d["fraction"]]
    assert 3000.0 < max(max(d["rpm"]) for d in rotors) <= 6000.0


def _tlog(path, msgs):
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    with TlogWriter(path) as w:
        for k, m in enumerate(msgs):
            w.write_frame(m.pack(enc), 1_000_000 + k)


def test_export_refuses_bad_input_clearly(hop_tlog, tmp_path):
    """As a process (exit code and message), then the other cases through export_tlog itself."""
    garbage = tmp_path / "garbage.tlog"
    garbage.write_bytes(bytes(range(256)) * 20)
    r = run_gcs("export", garbage, tmp_path / "g.mcap")
    assert r.returncode == 3 and "not a tlog, or no MAVLink records in it" in r.stderr
    assert not (tmp_path / "g.mcap").exists()
    r = run_gcs("export", hop_tlog, tmp_path / "no" / "such" / "dir.mcap")
    assert r.returncode == 3 and "cannot write the MCAP file: No such file or directory" in r.stderr
    # a tlog cut off inside a record (a killed recorder): the complete records, and a warning
    data = hop_tlog.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:len(data) // 3 + 7])
    r = run_gcs("export", cut, tmp_path / "cut.mcap")
    assert r.returncode == 0 and "ends inside a record" in r.stderr, r.output
    msgs, _, _ = read_mcap(tmp_path / "cut.mcap")
    ropes = sum(m.get_type() == "ROPE_STATE" and m.get_srcSystem() == 1 for _, m in read_tlog(cut))
    assert ropes > 10 and sum(t == "/rope" for t, _, _ in msgs) == ropes
    hb = tmp_path / "heartbeats.tlog"
    _tlog(hb, [mav.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)] * 3)
    bad_vehicle = tmp_path / "v.toml"
    bad_vehicle.write_text("[balloon]\nvolume_m3 = -1\n")
    for args, words in (((tmp_path / "missing.tlog", tmp_path / "m.mcap"), "no such file"),
                        ((hb, tmp_path / "h.mcap"), "nothing to export: no LOCAL_POSITION_NED or ROPE_STATE"),
                        ((hop_tlog, tmp_path), "cannot write the MCAP file: Is a directory"),
                        ((hop_tlog, hop_tlog), "is the tlog itself"),
                        ((hop_tlog, tmp_path / "v.mcap", bad_vehicle), "not a vehicle file")):
        with pytest.raises(BadFile, match=words):
            export_tlog(*args)
    assert not (tmp_path / "h.mcap").exists() and not (tmp_path / "m.mcap").exists()


def _proto_decoders(channels):
    """channel id -> decode(bytes) from the advertised schemas (protobuf FileDescriptorSet, base64)."""
    out = {}
    for ch in channels:
        if ch["encoding"] == "json":
            out[ch["id"]] = lambda b: json.loads(b)
            continue
        fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
        pool = descriptor_pool.DescriptorPool()
        for fd in fds.file:
            pool.Add(fd)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
        out[ch["id"]] = cls.FromString
    return out


def test_monitor_serves_the_flight_live_over_the_foxglove_websocket_protocol(tmp_path):
    """A client of the Foxglove WebSocket protocol gets serverInfo, the advertisement of every channel
    with its schema, and, once subscribed, messages that decode with those schemas; the same as
    the export of the tlog recorded in the same run. --foxglove-host: the server listens on
    127.0.0.2 (loopback, not the default address); --vehicle-file: the balloon of that file."""
    bus = new_bus()
    port = free_port()
    tlog = tmp_path / "live.tlog"
    vehicle = tmp_path / "big_balloon.toml"
    text = (ROOT / "vehicles" / "vamex_hexrotor.toml").read_text()
    assert "volume_m3 = 5.51 " in text
    vehicle.write_text(text.replace("volume_m3 = 5.51 ", "volume_m3 = 8.0 "))
    with mock_vehicle_process(bus.vehicle_url, speed=5.0):
        mon = subprocess.Popen(GCS + ["--connect", bus.gcs_url, "--timeout", "10", "--tlog", str(tlog), "monitor",
                                      "--foxglove", str(port), "--foxglove-host", "127.0.0.2",
                                      "--vehicle-file", str(vehicle)],
                               env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            ws = None
            deadline = time.monotonic() + 20
            while ws is None:
                try:
                    ws = connect(f"ws://127.0.0.2:{port}", subprotocols=SUBPROTOCOLS, open_timeout=2)
                except OSError:
                    assert time.monotonic() < deadline and mon.poll() is None, mon.communicate()
                    time.sleep(0.2)
            with pytest.raises(OSError):         # not on the default address
                connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=2)
            with ws:
                assert ws.subprotocol == "foxglove.sdk.v1"
                info = json.loads(ws.recv(timeout=5))
                assert info["op"] == "serverInfo"
                channels = {}
                while len(channels) < len(SCHEMAS):
                    m = json.loads(ws.recv(timeout=5))
                    if m["op"] == "advertise":
                        channels.update({c["topic"]: c for c in m["channels"]})
                assert {t: (c["schemaName"], c.get("schemaEncoding", "protobuf" if c["encoding"] == "protobuf"
                                                    else "jsonschema")) for t, c in channels.items()} == SCHEMAS
                subs = {k + 1: c for k, c in enumerate(channels.values())}
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": k, "channelId": c["id"]}
                                                                          for k, c in subs.items()]}))
                decode = _proto_decoders(channels.values())
                got = defaultdict(list)
                end = time.monotonic() + 3.0
                while time.monotonic() < end:
                    frame = ws.recv(timeout=3)
                    if isinstance(frame, bytes):
                        assert frame[0] == 0x01                     # opcode Message Data
                        sub, log_time = struct.unpack_from("<IQ", frame, 1)
                        ch = subs[sub]
                        got[ch["topic"]].append((log_time, decode[ch["id"]](frame[13:])))
            stopped = time.monotonic()
            mon.terminate()                     # SIGTERM: the monitor, its server and its tlog end within 2 s
            out, err = mon.communicate(timeout=10)
            assert time.monotonic() - stopped < 2.0
        finally:
            if mon.poll() is None:
                mon.kill()
                mon.communicate()
    assert mon.returncode == 0, err
    assert f"open connection ws://127.0.0.2:{port}" in err
    assert set(got) == set(SCHEMAS), {t: len(v) for t, v in got.items()}
    assert all(len(got[t]) >= 5 for t in ("/tf", "/scene", "/rope", "/setpoint")), {t: len(v) for t, v in got.items()}
    balloon = [e for _, s in got["/scene"] for e in s.entities if e.id == "balloon"]
    diameter = load_geometry(vehicle).balloon_diameter_m
    assert abs(math.pi / 6 * diameter ** 3 - 8.0) < 1e-9
    assert balloon and all(e.spheres[0].size.x == diameter for e in balloon)
    # the same messages as the export of the tlog the monitor recorded meanwhile
    r = run_gcs("export", tlog, tmp_path / "live.mcap")
    assert r.returncode == 0, r.output
    exported = {(t, json.dumps(d, sort_keys=True)) for topic, t, d in read_mcap(tmp_path / "live.mcap")[0]
                if topic == "/rope"}
    live = {(t, json.dumps(d, sort_keys=True)) for t, d in got["/rope"]}
    assert live <= exported and len(live) >= 5


def test_monitor_refuses_a_foxglove_port_in_use():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = run_gcs("--connect", new_bus().gcs_url, "--timeout", "1", "monitor", "--foxglove", str(port), "--once")
    assert r.returncode == 1 and f"cannot serve Foxglove on 127.0.0.1:{port}" in r.stderr, r.output
    assert "Address already in use" in r.stderr


def test_log_times_never_decrease_across_a_new_simulator_run():
    """A tlog of two runs (the vehicle clock starts again at 0): the second run's log times go on
    from the first's end; a message a little older than the last (another clock) keeps the last."""
    from groundstation.foxglove_scene import FlightScene

    scene = FlightScene(load_geometry())
    rope = lambda t: mav.MAVLink_rope_state_message(t, 0, 0, -5, 0, 0, 0, 5, 0.1, 1.5, 0.0)   # noqa: E731
    times = [scene.feed(rope(t))[0][1] for t in (5_000_000, 6_000_000, 5_999_000, 100_000, 200_000)]
    assert times == [5_000_000_000, 6_000_000_000, 6_000_000_000, 6_000_000_000, 6_100_000_000]
