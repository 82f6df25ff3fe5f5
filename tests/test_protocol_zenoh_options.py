"""Session options of zenoh URLs: the low-latency transport and the URL parsing shared with vamex-fsw."""
import uuid

import pytest

from protocol import mavlink_vamex as mav
from protocol.link_zenoh import SESSION_PARAMS, session_options
from protocol.links import LinkError, open_link
from sitl.processes import free_port


def heartbeat():
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_HEXAROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)


def recv_one(link, timeout_s=3.0):
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msgs = link.recv(0.05)
        if msgs:
            return msgs
    return []


def test_session_options_parse_every_session_parameter():
    url = ("zenoh/vamex/1?role=fsw&mode=client&scouting=off&listen=tcp/127.0.0.1:1,tcp/127.0.0.1:2"
           "&connect=tcp/127.0.0.1:3&config=z.json5&lowlatency=on")
    assert session_options(url) == {
        "mode": "client",
        "multicast_scouting": False,
        "listen": ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"],
        "connect": ["tcp/127.0.0.1:3"],
        "config_file": "z.json5",
        "lowlatency": True,
    }
    assert "lowlatency" in SESSION_PARAMS and "role" not in SESSION_PARAMS
    with pytest.raises(LinkError, match="on/off"):
        session_options("zenoh/vamex/1?lowlatency=fast")


@pytest.mark.parametrize("fsw_lowlatency", ["on", "off"])
def test_lowlatency_links_exchange_frames_both_ways(fsw_lowlatency):
    port = free_port()
    prefix = f"vamex/ll{uuid.uuid4().hex[:8]}"
    sim = open_link(f"zenoh/{prefix}?role=sim&scouting=off&lowlatency=on&listen=tcp/127.0.0.1:{port}")
    try:
        fsw = open_link(
            f"zenoh/{prefix}?role=fsw&scouting=off&lowlatency={fsw_lowlatency}&connect=tcp/127.0.0.1:{port}"
        )
        try:
            assert sim.wait_ready(3.0) and fsw.wait_ready(3.0), "low-latency sessions did not match"
            sim.send_messages([heartbeat()])
            assert [m.get_type() for m in recv_one(fsw)] == ["HEARTBEAT"]
            fsw.send_messages([heartbeat(), heartbeat()])  # two frames in one sample
            got = recv_one(sim)
            assert [m.get_type() for m in got] == ["HEARTBEAT", "HEARTBEAT"]
        finally:
            fsw.close()
    finally:
        sim.close()


def test_lockstep_bursts_on_a_saturated_cpu_lose_nothing():
    # zenoh's default congestion control (DROP) lost 2-3 % of such bursts on this 2-core machine
    # with the CPU busy (and this test failed with congestion=drop on the sim end); the lockstep
    # roles publish with BLOCK, so every frame arrives
    import os
    import subprocess
    import sys

    port = free_port()
    prefix = f"vamex/cc{uuid.uuid4().hex[:8]}"
    hogs = []
    a = open_link(f"zenoh/{prefix}?role=sim&scouting=off&listen=tcp/127.0.0.1:{port}")
    try:
        b = open_link(f"zenoh/{prefix}?role=fsw&scouting=off&connect=tcp/127.0.0.1:{port}")
        try:
            assert a.congestion == b.congestion == "block"
            assert a.wait_ready(3.0) and b.wait_ready(3.0)
            hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                    for _ in range(os.cpu_count() or 2)]
            got = 0
            for _ in range(200):
                for _ in range(10):
                    a.send_messages([heartbeat(), heartbeat()])
                want = got + 20
                while got < want:
                    msgs = recv_one(b, 5.0)
                    assert msgs, f"{want - got} frames of a burst never arrived"
                    got += len(msgs)
            assert got == b.stats.rx_frames == a.stats.tx_frames == 4000
        finally:
            b.close()
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        a.close()


def test_congestion_control_defaults_by_role_and_is_chosen_by_url():
    prefix = f"vamex/cc{uuid.uuid4().hex[:8]}"
    expected = {"sim": "block", "fsw": "block", "gcs": "drop", "fsw-gcs": "drop"}
    for role, congestion in expected.items():
        link = open_link(f"zenoh/{prefix}?role={role}&scouting=off")
        try:
            assert link.congestion == congestion, role
        finally:
            link.close()
    link = open_link(f"zenoh/{prefix}?role=sim&scouting=off&congestion=drop")
    assert link.congestion == "drop"
    link.close()
    with pytest.raises(LinkError, match="congestion"):
        open_link("zenoh/vamex/1?role=sim&scouting=off&congestion=maybe")
