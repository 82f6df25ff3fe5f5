"""Autopilot.step_truth (vamex-fsw's compiled step, issue 12) against Autopilot.step: the same
datagrams of a real flight, decoded whole with the truth numbers on one side and as light
messages on the other, give the same answers and leave the same navigator, bit for bit, although
on truth navigation step_truth steps the navigator only after the answer (finish_step)."""
from pathlib import Path

import numpy as np
import pytest

from flightsw.autopilot import Autopilot, answer_values
from flightsw.autopilot_config import load_autopilot_config
from flightsw.control.controller_params import load_controller_params
from flightsw.navigation.navigator import Navigator
from protocol import mavlink_vamex as mv
from protocol.hot_codec import LAYOUTS, parse_frames
from protocol.hot_encode import geodesy_constants
from protocol.missions import load_mission
from protocol.sensor_messages import FrameAssembler
from simulator import plant
from simulator.lockstep import Lockstep
from simulator.params import DEFAULT_VEHICLE, load_vehicle
from simulator.sensors.suite import SensorSuite

ROOT = Path(__file__).resolve().parent.parent
SYS = 1


def _wire(msg):
    """The answer packed and parsed as the link would carry it."""
    return mv.MAVLink(None).decode(bytearray(msg.pack(mv.MAVLink(None, srcSystem=SYS, srcComponent=1))))


def _autopilot(navigation):
    cfg, limits = load_autopilot_config(navigation=navigation)
    return Autopilot(load_controller_params(), cfg, limits,
                     mission=load_mission(ROOT / "missions" / "short_hop.plan"), navigator=Navigator())


def _datagram(ls, seq):
    """The simulator's datagram of its state now, as vamex-sim sends it (the first exchange
    through the codec, without its HIL_ACTUATOR_SCALE)."""
    got = ls.state_datagram(seq, SYS, 25)
    if got is not None:
        return got[0]
    msgs = [m for m in ls.state_messages() if m.get_type() != "HIL_ACTUATOR_SCALE"]
    pk = mv.MAVLink(None, srcSystem=SYS, srcComponent=25)
    return b"".join(m.pack(pk) for m in msgs)


def _nav_state(ap):
    return [a.copy() for a in ap.navigator.arrays()] + [ap.navigator.meas.copy()]


def _signatures():
    """Compiled versions of the exchange path's numba functions."""
    from flightsw import autopilot
    from flightsw.navigation import navigator
    from protocol import hot_decode
    return {f.__name__: len(f.signatures) for f in (autopilot.command_from_into, autopilot.command_step_into,
                                                    hot_decode.decode_step_into, navigator.navigator_step_into)}


@pytest.mark.parametrize("navigation", ["truth", "estimator"])
def test_step_truth_answers_and_navigates_as_step(navigation):
    vp = load_vehicle(DEFAULT_VEHICLE)
    p = plant.pack(vp)
    ls = Lockstep(vp, period_us=4000, end_time_us=30_000_000, log=False, p=p, sensors=SensorSuite(p, 7))
    fast, slow = _autopilot(navigation), _autopilot(navigation)
    from flightsw.process import _warm_up
    _warm_up(fast)           # what vamex-fsw compiles before the first state: nothing after it
    compiled = _signatures()
    fa_fast, fa_slow = FrameAssembler(), FrameAssembler()
    fa_fast.truth_geodesy = geodesy_constants(fast.origin)
    for ap in (fast, slow):
        ap.check_actuator_scale(ls.scale_message())
    fa_fast.require_announcement = fa_slow.require_announcement = navigation == "estimator"
    lay = LAYOUTS[mv.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS]
    steps = 0
    seq = 0
    while not ls.end_reached:
        data = _datagram(ls, seq)
        seq = (seq + 10) % 256
        if steps >= 400 and not slow.armed:   # commands between exchanges, as from a ground station
            results = [ap.arm(hil_fresh=True)[0] for ap in (fast, slow)]    # (on the estimator: once
            assert results[0] == results[1]                                 # it has aligned)
            if results[0] == 0:               # the mode changes at the next control step
                assert fast.start_mission()[0] == slow.start_mission()[0] == 0
        whole = fa_fast.decode_whole_step(data, SYS)
        ref = fa_slow.decode_whole_step(data, SYS)
        if whole is None:
            answer = slow_answer = None
            for m in parse_frames(data, None, light=True)[0]:
                closed = fa_fast.feed(m) if m.get_msgId() != mv.MAVLINK_MSG_ID_ROPE_STATE else None
                fa_slow.feed(m) if m.get_msgId() != mv.MAVLINK_MSG_ID_ROPE_STATE else None
            hil, rope = parse_frames(data, None, light=True)[0][-2:]
            answer = fast.step(hil, rope, closed)
            slow_answer = slow.step(hil, rope, closed)
            assert answer.controls == slow_answer.controls
            ls.handle(_wire(answer))
        else:
            assert fa_fast.truth_ok
            frame, state_pos, _ = whole
            hil, rope = parse_frames(data[state_pos:], None, light=True)[0]
            key = fast.step_truth(fa_fast.last_closed, fa_fast.truth, frame)
            values = answer_values(key)           # what vamex-fsw sends, as the message would pack
            want = slow.step(hil, rope, ref[0])
            assert values == lay.values_of(want)
            if navigation == "truth":             # the estimate waits for the answer ...
                assert fast._deferred is not None
            fast.finish_step()                    # ... and is then the same
            fast.truth_messages_from(data, state_pos)
            assert fast.hil == slow.hil and fast.rope == slow.rope      # what telemetry reads
            for a, b in zip(_nav_state(fast), _nav_state(slow)):
                np.testing.assert_array_equal(a, b)
            ls.handle(_wire(lay.message(values)))
            steps += 1
        ls.step()
    assert steps >= 7400
    assert _signatures() == compiled       # a function left out of _warm_up compiles mid-flight
    assert fast.quick_steps > 0.8 * steps and slow.quick_steps == 0     # the flight, not the ground
    assert fast.mode == slow.mode and fast.stats == slow.stats
    assert fast.t_us == slow.t_us and fast.meas.tolist() == slow.meas.tolist()
    assert slow.navigator.aligned
    # it took off and landed: the touchdown changes the mode inside a control step, after the
    # navigator's step on the ground flag of the mode before it
    if navigation == "truth":             # (on the estimator it aligns first: no landing by then)
        assert any("touchdown" in text for _, text in slow.events), slow.events
    assert fast.events == slow.events


def test_the_compiled_exchange_answers_as_step():
    """vamex-fsw's whole exchange in one compiled call (flightsw/quick_exchange.py), driven as
    flightsw/process.py drives it, against Autopilot.step on the same datagrams: the same answer
    bytes (framed in the call with the link's sequence number), navigator, mode, counters and
    events; most of the flight goes that way, and nothing compiles after the warm-up."""
    from flightsw import quick_exchange as Q
    from flightsw.process import _warm_up
    from protocol.hot_codec import encode_frame
    from protocol.hot_decode import whole_step_closed
    vp = load_vehicle(DEFAULT_VEHICLE)
    p = plant.pack(vp)
    ls = Lockstep(vp, period_us=4000, end_time_us=30_000_000, log=False, p=p, sensors=SensorSuite(p, 7))
    quick, slow = _autopilot("truth"), _autopilot("truth")
    _warm_up(quick)
    compiled = _signatures() | {"quick_exchange_into": len(Q.quick_exchange_into.signatures)}
    fa_q, fa_slow = FrameAssembler(), FrameAssembler()
    fa_q.truth_geodesy = geodesy_constants(quick.origin)
    for ap in (quick, slow):
        ap.check_actuator_scale(ls.scale_message())
    qx = Q.QuickExchange()
    lay = LAYOUTS[mv.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS]
    answered = commanded = 0
    seq = 0
    answer_seq = 3
    while not ls.end_reached:
        data = _datagram(ls, seq)
        seq = (seq + 10) % 256
        if ls.t_us == 1_600_000 and not slow.armed:
            for ap in (quick, slow):
                assert ap.arm(hil_fresh=True)[0] == 0 and ap.start_mission()[0] == 0
        ref = fa_slow.decode_whole_step(data, SYS)
        t_quick = quick.quick_time()
        poisoned = ls.t_us == 12_000_000           # a command that is not finite, once: held controls
        if poisoned:
            assert t_quick is not None and quick.x.tolist() == slow.x.tolist()
            saved = quick.x.copy()
            quick.x[:] = slow.x[:] = np.nan
        if ref is None or t_quick is None:        # the other paths: tested above
            whole = fa_q.decode_whole_step(data, SYS)
            assert (whole is None) == (ref is None)
            if whole is None:
                closed = None
                for m in parse_frames(data, None, light=True)[0]:
                    if m.get_msgId() != mv.MAVLINK_MSG_ID_ROPE_STATE:
                        closed = fa_q.feed(m)
                        fa_slow.feed(m)
                hil, rope = parse_frames(data, None, light=True)[0][-2:]
                answer, want = quick.step(hil, rope, closed), slow.step(hil, rope, closed)
                values = lay.values_of(answer)
            else:
                values = answer_values(quick.step_truth(fa_q.last_closed, fa_q.truth, whole[0]))
                quick.finish_step()
                hil, rope = parse_frames(data[whole[1]:], None, light=True)[0]
                want = slow.step(hil, rope, ref[0])
        else:
            status, frame, info = qx.run(data, fa_q, SYS, quick, t_quick, quick.quick_flag(), answer_seq, SYS, 1)
            assert status in (Q.Q_ANSWERED, Q.Q_COMMANDED)
            sent = qx.answer() if status == Q.Q_ANSWERED else None
            assert whole_step_closed(fa_q, frame, info) is not None
            key = quick.quick_answered(fa_q.last_closed, frame, status == Q.Q_ANSWERED)
            quick.finish_step()
            values = answer_values(key)
            hil, rope = parse_frames(data[info[3]:], None, light=True)[0]
            want = slow.step(hil, rope, ref[0])
            if sent is not None:
                answered += 1
                assert sent == encode_frame(mv.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, values, answer_seq, SYS, 1)
            else:
                commanded += 1
            answer_seq = (answer_seq + 1) % 256
        assert values == lay.values_of(want)
        for a, b in zip(_nav_state(quick), _nav_state(slow)):
            np.testing.assert_array_equal(a, b)
        if poisoned:
            quick.x[:] = slow.x[:] = saved
        ls.handle(_wire(lay.message(values)))
        ls.step()
    assert answered > 0.8 * ls.counters.exchanges and commanded == 1
    assert _signatures() | {"quick_exchange_into": len(Q.quick_exchange_into.signatures)} == compiled
    assert quick.mode == slow.mode and quick.stats == slow.stats and quick.events == slow.events
    assert any("touchdown" in text for _, text in slow.events), slow.events
    assert quick.r_c.tolist() == slow.r_c.tolist() and quick.v_c.tolist() == slow.v_c.tolist()


def test_vamex_fsw_sends_the_compiled_answers_in_its_link_sequence():
    """FlightSoftware itself (flightsw/process.py, _whole_step) on a loopback simulator link, fed
    the simulator's datagrams: each state gets one answer, one HIL_ACTUATOR_CONTROLS frame that
    vamex-sim takes whole, with the link's next sequence number; most of the flight is answered
    by the compiled exchange, and nothing raises."""
    import time
    import uuid
    from flightsw.process import FlightSoftware
    from protocol.links import open_link
    vp = load_vehicle(DEFAULT_VEHICLE)
    p = plant.pack(vp)
    ls = Lockstep(vp, period_us=4000, end_time_us=20_000_000, log=False, p=p, sensors=SensorSuite(p, 7))
    name = f"unit-{uuid.uuid4().hex}"
    sim_end = open_link(f"loopback:{name}")
    ap = _autopilot("truth")
    fsw = FlightSoftware(ap, f"loopback:{name}", [], SYS, verbose=False)
    try:
        assert fsw.compiled_step
        ap.check_actuator_scale(ls.scale_message())
        seqs = []
        seq = 0
        while not ls.end_reached:
            if ls.t_us == 1_600_000:
                assert ap.arm(hil_fresh=True)[0] == 0 and ap.start_mission()[0] == 0
            fsw._on_sim_chunks([_datagram(ls, seq)], time.monotonic())
            seq = (seq + 10) % 256
            (answer,) = sim_end.recv_chunks(0.0)
            assert ls.take_answer(answer)
            seqs.append(answer[4])
            ls.step()
        assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))
        assert ap.quick_steps > 0.7 * len(seqs) and fsw.sim_errors == 0 and fsw.answer_ns > 0
        assert ls.counters.disarmed < 0.1 * len(seqs)          # it flew
    finally:
        fsw.close()
        sim_end.close()
