"""Lockstep.take_answer (vamex-sim's ordinary answer taken from the raw datagram, issue 12)
against parsing the datagram and handle() on each message: the same command, counters and
refusals over ordinary and spoiled answers; whatever it declines changes nothing."""
import math

import numpy as np

from protocol import mavlink_vamex as mv
from protocol.links import open_link
from simulator.lockstep import Lockstep
from simulator.params import DEFAULT_VEHICLE, load_vehicle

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
