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


def _pair(rx: str = ""):
    port = free_port()
    prefix = f"vamex/rx{uuid.uuid4().hex[:8]}"
    q = f"&rx={rx}" if rx else ""
    sim = open_link(f"zenoh/{prefix}?role=sim&scouting=off&lowlatency=on&listen=tcp/127.0.0.1:{port}{q}")
    fsw = open_link(f"zenoh/{prefix}?role=fsw&scouting=off&lowlatency=on&connect=tcp/127.0.0.1:{port}{q}")
    assert sim.wait_ready(3.0) and fsw.wait_ready(3.0)
    return sim, fsw


@pytest.mark.parametrize("rx", ["", "fifo", "callback"])
def test_lockstep_links_read_the_fifo_channel_or_a_callback(rx):
    """The lockstep roles read zenoh's FIFO channel by default (rx=fifo), the others a callback;
    either way every sample arrives, in order, and a wait with nothing to read lasts its timeout."""
    import time
    sim, fsw = _pair(rx)
    try:
        assert sim.rx == fsw.rx == (rx or "fifo")
        for k in range(20):
            sim.send(bytes([k]) * 40)
        got = []
        deadline = time.monotonic() + 3.0
        while len(got) < 20 and time.monotonic() < deadline:
            got += fsw.recv_chunks(0.05)
        assert got == [bytes([k]) * 40 for k in range(20)]
        fsw.send(b"answer")
        assert sim.recv_chunks(2.0) == [b"answer"]
        t0 = time.monotonic()
        assert sim.recv_chunks(0.2) == []
        assert 0.19 < time.monotonic() - t0 < 0.5
    finally:
        fsw.close()
        sim.close()
    with pytest.raises(LinkError, match="rx="):
        open_link("zenoh/vamex/1?role=sim&scouting=off&rx=thread")


def test_a_signal_ends_a_fifo_wait_at_once():
    """A zenoh FIFO wait, its spin included, ends at a signal (install_signal_wakeup), as the
    socket links' waits do: the programs stop within their 2 s."""
    import subprocess
    import sys
    import textwrap
    from pathlib import Path
    port = free_port()
    code = textwrap.dedent(f"""
        import os, signal, threading, time, uuid
        from protocol.links import open_link
        from protocol.wakeup import install_signal_wakeup, signal_count
        install_signal_wakeup()
        signal.signal(signal.SIGUSR1, lambda s, f: None)
        prefix = "vamex/sig" + uuid.uuid4().hex[:8]
        sim = open_link(f"zenoh/{{prefix}}?role=sim&scouting=off&listen=tcp/127.0.0.1:{port}")
        fsw = open_link(f"zenoh/{{prefix}}?role=fsw&scouting=off&connect=tcp/127.0.0.1:{port}")
        assert sim.wait_ready(3.0) and fsw.wait_ready(3.0)
        for spin_s in (3.0, 0.0):                     # in the spin (it alone would outlast the test), and after
            sim.spin_s = spin_s
            sim.send(b"state")
            threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGUSR1)).start()
            t0 = time.monotonic(); got = sim.recv_chunks(5.0); dt = time.monotonic() - t0
            print(got, 0.15 < dt < 1.0)
        print(signal_count())
        fsw.close(); sim.close()
    """)
    root = Path(__file__).resolve().parent.parent
    r = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:3] == ["[] True", "[] True", "2"]


def test_the_single_runtime_is_set_unless_the_user_set_one(monkeypatch):
    import os
    from protocol import zenoh_runtime as zr
    monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
    assert zr.use_single_runtime() and os.environ["ZENOH_RUNTIME"] == zr.SINGLE_RUNTIME
    monkeypatch.setenv("ZENOH_RUNTIME", "()")
    assert not zr.use_single_runtime() and os.environ["ZENOH_RUNTIME"] == "()"
