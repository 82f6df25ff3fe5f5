"""The compiled step encoder (protocol/hot_encode.py) against the codec + pymavlink, byte for byte."""
import math

import numpy as np
import pytest

from protocol import codec, hot_encode
from protocol import mavlink_vamex as mv
from protocol import sensor_frame as F
from protocol.geodesy import MARS_ORIGIN, GeodeticOrigin
from protocol.sensor_messages import WireSettings, step_messages

WIRE = WireSettings(min_distance_m=0.05, max_distance_m=100.0, sigma_band_m=10.0, sigma_near_m=0.02,
                    sigma_far_m=0.05)


def reference(t_us, x, out, frame, wire, origin, seq, sysid, compid):
    """What the simulator sent before: codec messages packed by pymavlink itself (or the
    codec's exception)."""
    xs, o = x.tolist(), out.tolist()
    hil = codec.encode_hil_state(t_us, xs[0:3], xs[3:6], xs[6:10], xs[10:13], o[0:3], origin)
    rope = codec.encode_rope_state(t_us, o[3:6], o[6:9], o[9], o[10], o[11], o[12])
    sensed, n = step_messages(frame, wire) if frame is not None else ([], 0)
    mav = mv.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    frames = []
    for k, m in enumerate(sensed + [hil, rope]):
        mav.seq = (seq + k) % 256
        frames.append(m.pack(mav))
    return b"".join(frames), len(frames), n


def random_state(rng, wild=False):
    x = np.empty(13)
    x[0:2] = rng.uniform(-400, 400, 2)
    x[2] = rng.uniform(-150, 2)
    x[3:6] = rng.normal(0, 400 if wild else 5, 3)          # wild: past the int16 cm/s range
    q = rng.normal(size=4)
    x[6:10] = q / np.linalg.norm(q)
    x[10:13] = rng.normal(0, 3, 3)
    out = np.empty(13)
    out[0:3] = rng.normal(0, 500 if wild else 5, 3)         # wild: past the int16 mG range
    out[3:6] = rng.normal(0, 20, 3)
    out[6:9] = rng.normal(0, 2, 3)
    out[9], out[10] = rng.uniform(10, 30), rng.uniform(0, 5)
    out[11], out[12] = rng.uniform(-1.6, 1.6), rng.uniform(-3.1, 3.1)
    return x, out


def random_frame(rng, t_us):
    f = F.new_frame()
    f[F.F_TIME] = t_us
    if rng.random() < 0.8:
        f[F.F_IMU_VALID] = 1.0
        f[F.F_IMU_DT] = 0.004
        f[F.F_ACC:F.F_ACC + 3] = rng.normal(0, 4, 3)
        f[F.F_GYR:F.F_GYR + 3] = rng.normal(0, 1, 3)
    if rng.random() < 0.5:
        f[F.F_BARO_VALID] = 1.0
        f[F.F_BARO_P] = rng.uniform(900, 1300)
    if rng.random() < 0.5:
        f[F.F_ALT_VALID] = 1.0
        f[F.F_ALT_RANGE] = math.nan if rng.random() < 0.2 else rng.uniform(0.05, 100.0)
    if rng.random() < 0.4:
        f[F.F_FLOW_QUALITY] = float(rng.integers(0, 256))
        f[F.F_FLOW_DT] = rng.choice([0.04, 0.05, 0.0333])
        f[F.F_FLOW_DIST] = math.nan if rng.random() < 0.3 else rng.uniform(0, 90)
        if f[F.F_FLOW_QUALITY] > 0 and rng.random() < 0.8:
            f[F.F_FLOW_VALID] = 1.0
            f[F.F_FLOW_X], f[F.F_FLOW_Y] = rng.normal(0, 0.05, 2)
    if rng.random() < 0.3:
        n = int(rng.integers(1, 17))
        ids = rng.choice(np.arange(1, 200), n, replace=False)
        f[F.F_BEACON_COUNT] = n
        for i in range(n):
            f[F.F_BEACON + 2 * i] = ids[i]
            f[F.F_BEACON + 2 * i + 1] = math.nan if rng.random() < 0.2 else rng.uniform(1, 300)
    if rng.random() < 0.5:
        flags = int(rng.choice([1, 2, 3, 6, 7]))
        f[F.F_ROPE_FLAGS] = flags
        f[F.F_ROPE_GAMMA], f[F.F_ROPE_CHI] = rng.uniform(-1.6, 1.6), rng.uniform(-3.14, 3.14)
        f[F.F_ROPE_TENSION] = rng.uniform(0, 8)
    return f


def test_cpython_hypot_bit_for_bit():
    rng = np.random.default_rng(5)
    for scale in (1.0, 1e-3, 3.4e6, 1e150, 1e-150):
        xy = rng.normal(0, scale, (20000, 2))
        got = [hot_encode.py_hypot(a, b) for a, b in xy]
        assert got == [math.hypot(a, b) for a, b in xy]
    assert hot_encode.py_hypot(0.0, -0.0) == 0.0 and hot_encode.py_hypot(-3.0, 4.0) == 5.0


def test_geodesy_bit_for_bit():
    from protocol.geodesy import ned_to_geodetic
    rng = np.random.default_rng(6)
    g = hot_encode.geodesy_constants(MARS_ORIGIN)
    for n, e, d in np.column_stack([rng.uniform(-2e3, 2e3, (30000, 2)), rng.uniform(-500, 10, 30000)]):
        assert hot_encode.ned_to_geodetic_deg(n, e, d, g) == ned_to_geodetic((n, e, d), MARS_ORIGIN)


@pytest.mark.parametrize("sensed", [False, True])
def test_step_datagram_is_pymavlinks(sensed):
    rng = np.random.default_rng(7 + sensed)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE if sensed else None)
    for k in range(3000):
        t_us = 4000 * k + int(rng.integers(0, 3)) * 1000
        x, out = random_state(rng, wild=k % 7 == 0)
        frame = random_frame(rng, t_us) if sensed else None
        seq, sysid, compid = int(rng.integers(0, 256)), int(rng.integers(1, 256)), int(rng.integers(0, 256))
        want = reference(t_us, x, out, frame, WIRE, MARS_ORIGIN, seq, sysid, compid)
        got = enc.encode(t_us, x, out, frame, seq, sysid, compid)
        assert got == want, k


def test_other_origin_and_wire():
    origin = GeodeticOrigin(lat_deg=22.5, lon_deg=170.0, h_m=-2000.0)
    wire = WireSettings(min_distance_m=0.2, max_distance_m=40.0)     # covariance unknown (255)
    enc = hot_encode.StepEncoder(origin, wire)
    rng = np.random.default_rng(9)
    for k in range(300):
        x, out = random_state(rng)
        f = random_frame(rng, 1000 * k)
        if f[F.F_ALT_VALID] == 1.0 and not math.isnan(f[F.F_ALT_RANGE]):
            f[F.F_ALT_RANGE] = rng.uniform(0.2, 40.0)
        assert enc.encode(1000 * k, x, out, f, k % 256, 3, 51) == reference(1000 * k, x, out, f, wire, origin,
                                                                          k % 256, 3, 51)


def _spoil(rng, x, out, f):
    """One value the codec must judge: NaN, inf, float32 overflow, out of range, not whole."""
    what = int(rng.integers(0, 12))
    bad = rng.choice([math.nan, math.inf, -math.inf, 1e39, -1e39])
    if what == 0:
        x[int(rng.integers(0, 13))] = bad
    elif what == 1:
        out[int(rng.integers(0, 13))] = bad
    elif what == 2:
        f[F.F_IMU_VALID] = 1.0
        f[F.F_ACC + int(rng.integers(0, 6))] = bad
    elif what == 3:
        f[F.F_BARO_VALID], f[F.F_BARO_P] = 1.0, rng.choice([bad, -5.0, 0.0])
    elif what == 4:
        f[F.F_ALT_VALID], f[F.F_ALT_RANGE] = 1.0, rng.choice([bad, 0.01, 150.0])
    elif what == 5:
        f[F.F_FLOW_QUALITY], f[F.F_FLOW_DT], f[F.F_FLOW_VALID] = rng.choice([300.0, -2.0, 7.0]), 0.04, 1.0
        f[F.F_FLOW_X], f[F.F_FLOW_Y] = rng.choice([bad, 0.01]), math.nan
    elif what == 6:
        f[F.F_FLOW_QUALITY], f[F.F_FLOW_DT], f[F.F_FLOW_VALID] = 5.0, rng.choice([0.0, math.nan]), 1.0
        f[F.F_FLOW_X], f[F.F_FLOW_Y] = 0.01, 0.02
    elif what == 7:
        f[F.F_BEACON_COUNT] = rng.choice([0.5, 17.0, 2.0, -1.0])
        f[F.F_BEACON:F.F_BEACON + 4] = [3.0, rng.choice([bad, -1.0, 5.0]), 3.0, 4.0]
    elif what == 8:
        f[F.F_ROPE_FLAGS] = rng.choice([0.5, 8.0, 4.0, 1.0, 2.0])
        f[F.F_ROPE_GAMMA], f[F.F_ROPE_CHI], f[F.F_ROPE_TENSION] = rng.choice([bad, 3.5]), 0.1, bad
    elif what == 9:
        f[F.F_TIME] += 0.5
    elif what == 10:
        f[F.F_FLOW_QUALITY], f[F.F_FLOW_DT], f[F.F_FLOW_DIST] = 0.0, 0.04, rng.choice([bad, -1.0])
    else:
        x[2] = -1e9          # 1e9 m up: alt does not fit int32 mm


def test_refusals_are_the_codecs():
    """Spoiled inputs: wherever the codec raises, the compiled path declines (None); wherever it
    does not decline, the bytes are the codec's."""
    rng = np.random.default_rng(11)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE)
    declined = raised = 0
    for k in range(4000):
        x, out = random_state(rng)
        f = random_frame(rng, 4000 * k)
        _spoil(rng, x, out, f)
        try:
            want = reference(4000 * k, x, out, f, WIRE, MARS_ORIGIN, 0, 1, 51)
        except (codec.CodecError, ValueError, OverflowError):
            want = None
            raised += 1
        got = enc.encode(4000 * k, x, out, f, 0, 1, 51)
        if got is None:
            declined += 1
        else:
            assert got == want, k
    assert raised > 1000 and declined >= raised


def test_refused_wire_settings_go_the_codecs_way():
    wire = WireSettings(min_distance_m=0.05, max_distance_m=100.0, sigma_near_m=2.0, sigma_far_m=2.0)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, wire)       # sigma 2 m: 40000 cm^2 does not fit uint8
    f = F.new_frame()
    f[F.F_TIME] = 4000
    x, out = random_state(np.random.default_rng(1))
    assert enc.encode(4000, x, out, f, 0, 1, 51) is not None        # no altimeter reading: fine
    f[F.F_ALT_VALID], f[F.F_ALT_RANGE] = 1.0, 12.0
    assert enc.encode(4000, x, out, f, 0, 1, 51) is None
    with pytest.raises(codec.CodecError):
        reference(4000, x, out, f, wire, MARS_ORIGIN, 0, 1, 51)
