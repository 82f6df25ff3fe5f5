"""Lockstep.take_answer (vamex-sim's ordinary answer taken from the raw datagram, issue 12)
against parsing the datagram and handle() on each message: the same command, counters and
refusals over ordinary and spoiled answers; whatever it declines changes nothing."""
import math

import numpy as np
import pytest

from protocol import mavlink_vamex as mv
from protocol.links import open_link
from simulator import plant
from simulator.lockstep import Lockstep
from simulator.params import DEFAULT_VEHICLE, load_vehicle
from simulator.sensors.suite import SensorSuite

SYS = 1


def _state(ls):
    return (ls.counters.as_dict(), ls.has_command, ls.u_next.tolist(), ls.first_refusal, ls.t_us)


_LINK = open_link("loopback:take-answer")
_LINK.light = True           # as vamex-sim's simulator link parses


def _by_messages(ls, data):
    for m in _LINK.parse(data):
        ls.handle(m)


def _answer(rng, ls):
    """The flight software's answer to t_k, or a spoiled one."""
    t = ls.t_us
    controls = [float(np.float32(c)) for c in rng.uniform(0, 1, 6)] + [0.0] * 10
    mode, flags, src = 128, 1, SYS
    what = int(rng.integers(0, 12))
    if what == 0:
        t += int(rng.choice([-ls.period_us, ls.period_us, 1]))      # a late copy, a future time
    elif what == 1:
        controls[int(rng.integers(0, 6))] = float(rng.choice([math.nan, 1.5, -0.1, math.inf]))
    elif what == 2:
        flags = 0                                                    # not lockstep
    elif what == 3:
        src = SYS + 1
    elif what == 4:
        mode = 0                                                     # disarmed
    msg = mv.MAVLink_hil_actuator_controls_message(t, controls, mode, flags)
    pk = mv.MAVLink(None, srcSystem=src, srcComponent=1)
    data = msg.pack(pk)
    if what == 5:                                                    # a corrupt byte
        b = bytearray(data)
        b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        data = bytes(b)
    elif what == 6:                                                  # with a heartbeat
        data = mv.MAVLink_heartbeat_message(2, 0, 0, 0, 0, 3).pack(pk) + data
    elif what == 7:                                                  # cut short
        data = data[:int(rng.integers(1, len(data)))]
    elif what == 8:                                                  # twice in one datagram
        data = data + data
    return data


def test_take_answer_is_handle():
    rng = np.random.default_rng(5)
    vp = load_vehicle(DEFAULT_VEHICLE)
    a = Lockstep(vp, vehicle_id=SYS, log=False)
    b = Lockstep(vp, vehicle_id=SYS, log=False)
    taken = declined = 0
    for k in range(4000):
        if a.has_command:
            a.step()
            b.step()
        data = _answer(rng, a)
        before = _state(a)
        if a.take_answer(data):
            taken += 1
        else:
            assert _state(a) == before          # declined: nothing done
            declined += 1
            _by_messages(a, data)
        _by_messages(b, data)
        assert _state(a) == _state(b), k
        np.testing.assert_array_equal(a.x, b.x)
    c = a.counters
    assert taken > 2000 and declined > 700
    assert min(c.refused, c.stale, c.duplicates, c.not_lockstep, c.other_system, c.disarmed) > 0


@pytest.mark.parametrize("sensed", [False, True])
def test_take_step_is_take_answer_then_step(sensed):
    """take_step (the answer, the step and the next state's datagram in one compiled call)
    against take_answer or handle() and then step(): the same counters, plant state, sensor
    frame, truth log and datagrams, over ordinary and spoiled answers; whatever it declines
    changes nothing."""
    rng = np.random.default_rng(11)
    vp = load_vehicle(DEFAULT_VEHICLE)
    p = plant.pack(vp)
    a, b = (Lockstep(vp, vehicle_id=SYS, p=p, sensors=SensorSuite(p, 3) if sensed else None)
            for _ in range(2))
    stepped = declined = 0
    for k in range(1500):
        for ls in (a, b):
            if ls.has_command:
                ls.step()
        data = _answer(rng, a)
        seq = (7 * k) % 256
        before = _state(a)
        if a.take_step(data, seq, SYS, 25):
            stepped += 1
            assert b.take_answer(data)
            b.step()
            # the datagram take_step framed, and one framed after something else was sent
            assert a.state_datagram(seq, SYS, 25) == b.state_datagram(seq, SYS, 25)
            assert a.state_datagram((seq + 2) % 256, SYS, 25) == b.state_datagram((seq + 2) % 256, SYS, 25)
        else:
            assert _state(a) == before          # declined: nothing done
            declined += 1
            for ls in (a, b):
                if not ls.take_answer(data):
                    _by_messages(ls, data)
        assert _state(a) == _state(b), k
        np.testing.assert_array_equal(a.x, b.x)
        if sensed:
            np.testing.assert_array_equal(a.frame, b.frame)
    assert stepped > 400 and declined > 800
    assert a.counters.disarmed > 0
    ta, tb = a.truth(), b.truth()
    for key in ta:
        np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)


WARM_CHECK = r"""
import math, sys
import numpy as np
from protocol import mavlink_vamex as mv
from simulator import lockstep, plant
from simulator.lockstep import Lockstep
from simulator.params import DEFAULT_VEHICLE, load_vehicle
from simulator.process import warm_up
from simulator.sensors.suite import SensorSuite
vp = load_vehicle(DEFAULT_VEHICLE)
p = plant.pack(vp)
fns = (lockstep.exchange_into, lockstep.exchange_sensed_into)
pk = mv.MAVLink(None, srcSystem=1, srcComponent=1)
for sensed in (False, True):
    ls = Lockstep(vp, p=p, sensors=SensorSuite(p, 3) if sensed else None)
    warm_up(ls)
    before = [len(f.signatures) for f in fns]
    taken = 0
    for k in range(5):
        data = mv.MAVLink_hil_actuator_controls_message(ls.t_us, [0.5] * 6 + [0.0] * 10, 128, 1).pack(pk)
        taken += ls.take_step(bytes(data), k, 1, 25)
    print(taken, before == [len(f.signatures) for f in fns])
"""


def test_warm_up_loads_the_whole_exchange_call():
    """vamex-sim's warm_up loads take_step's compiled call with the types it is called with:
    nothing compiles in the middle of a flight (in a fresh interpreter, where nothing else
    has compiled it)."""
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", WARM_CHECK], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["5", "True", "5", "True"]


def test_an_answer_longer_than_its_message_is_left_to_the_parser():
    """A HIL_ACTUATOR_CONTROLS frame with a good CRC but a payload longer than the message's
    81 bytes: take_step and take_answer decline it (take_answer raised on it before), with
    nothing done; the parser then decides."""
    import struct
    from protocol.hot_codec import frame_crc
    vp = load_vehicle(DEFAULT_VEHICLE)
    ls = Lockstep(vp, vehicle_id=SYS, log=False)
    payload = struct.pack("<QQ16fB", ls.t_us, 1, *([0.5] * 6 + [0.0] * 10), 128) + b"\x07"
    body = bytes([len(payload), 0, 0, 0, SYS, 1]) + mv.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS.to_bytes(3, "little")
    frame = b"\xfd" + body + payload
    frame += frame_crc(frame[1:], mv.MAVLink_hil_actuator_controls_message.crc_extra)
    before = _state(ls)
    assert not ls.take_step(frame, 0, SYS, 25) and not ls.take_answer(frame)
    assert _state(ls) == before
    _by_messages(ls, frame)                 # whatever the parser makes of it, it does not raise
