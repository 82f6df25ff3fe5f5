"""Rotor telemetry (issue 13, item 3): ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW and ESC_STATUS as
PX4 streams them (flightsw/services/rotor_telemetry.py), ESC_STATUS on the wire as common.xml
defines it, and `vamex-gcs plot`'s rotor panel from a tlog recorded without --hil-tap.
The stream's rate and content in a running vamex-fsw: tests/test_fsw_process.py."""
import math

import numpy as np

from flightsw.services import rotor_telemetry as RT
from groundstation.plots import read_series
from protocol import mavlink_vamex as mav
from protocol.tlog import TlogWriter, read_tlog
from tests.test_gcs_support import run_gcs


def test_esc_status_is_common_xmls_message_on_the_wire():
    """Id 291, CRC extra 10, 57 bytes: the numbers of MAVLink's generated C headers, which PX4
    and QGroundControl are built with; a copy with another field order would have another CRC."""
    cls = mav.MAVLink_esc_status_message
    assert (cls.id, cls.crc_extra, cls.unpacker.size) == (291, 10, 57)
    assert cls.fieldnames == ["index", "time_usec", "rpm", "voltage", "current"]
    m = RT.esc_status(123_456_789, [0.25, 1.0, 0.0, 0.5, 0.81, 0.09], 6, 6000.0)
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    back = [mav.MAVLink(None).parse_char(x.pack(enc)) for x in m]
    assert [b.index for b in back] == [0, 4] and all(b.time_usec == 123_456_789 for b in back)
    assert list(back[0].rpm) + list(back[1].rpm) == [3000, 6000, 0, 4243, 5400, 1800, 0, 0]
    assert all(math.isnan(v) for b in back for v in list(b.voltage) + list(b.current))


def test_pwm_and_rpm_mappings():
    c = [0.0, 0.25, 0.5, 1.0, 1.2, -0.1]
    assert [RT.pwm_us(x, True) for x in c] == [1000, 1250, 1500, 2000, 2000, 1000]
    assert [RT.pwm_us(x, False) for x in c] == [900] * 6
    assert [RT.command_rpm(x, 6000.0) for x in c] == [0, 3000, 4243, 6000, 6000, 0]
    s = RT.servo_output_raw(2 ** 32 + 5, c, 6, True)
    assert s.time_usec == 5 and s.port == 0 and (s.servo1_raw, s.servo6_raw, s.servo7_raw, s.servo16_raw) == (1000, 1000, 0, 0)
    a = RT.actuator_output_status(7, c, 6)
    assert a.active == 6 and list(a.actuator[:6]) == c and len(a.actuator) == 32 and not any(a.actuator[6:])


def _write(path, msgs):
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    with TlogWriter(path) as w:
        for k, m in enumerate(msgs):
            w.write_frame(m.pack(enc), 1_000_000 + k)


def test_plot_prefers_the_lockstep_answers_whatever_comes_first(tmp_path):
    """A log recorded with --hil-tap has both the 250 Hz HIL_ACTUATOR_CONTROLS and the vehicle's
    10 Hz ACTUATOR_OUTPUT_STATUS of the same commands; the plot takes the finer one even when
    the other comes first (which one does depends on how the two links' first frames race)."""
    ctl = [0.25] * 6 + [0.0] * 10
    msgs = [RT.actuator_output_status(0, ctl, 6), mav.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, 0)]
    msgs += [mav.MAVLink_hil_actuator_controls_message(t * 4000, ctl, 0, 1) for t in range(30)]
    _write(tmp_path / "both.tlog", msgs)
    s = read_series(tmp_path / "both.tlog")
    assert s.rotor_source == "HIL_ACTUATOR_CONTROLS" and len(s.rotor_t) == 30
    _write(tmp_path / "aos.tlog", msgs[:2])
    s = read_series(tmp_path / "aos.tlog")
    assert s.rotor_source == "ACTUATOR_OUTPUT_STATUS" and s.rotor_frac == [[0.5] * 6]


def test_plot_fills_the_rotor_panel_from_the_vehicles_own_stream(hop_tlog, tmp_path):
    """The short hop flown by vamex-sim + vamex-fsw, recorded without --hil-tap: the rotor panel
    is drawn from ACTUATOR_OUTPUT_STATUS at 10 Hz, in rpm through the vehicle's HIL_ACTUATOR_SCALE,
    and its rpm are the ESC_STATUS rpm of the same instants (to the integer those round to)."""
    types = {m.get_type() for _, m in read_tlog(hop_tlog)}
    assert "HIL_ACTUATOR_CONTROLS" not in types
    r = run_gcs("plot", hop_tlog, "-o", tmp_path / "hop.png")
    assert r.returncode == 0, r.output
    stats = dict(line.strip().split(": ", 1) for line in r.stdout.splitlines()[1:])
    assert stats["rotor_source"] == "ACTUATOR_OUTPUT_STATUS"
    assert "no HIL_ACTUATOR_CONTROLS" not in r.stdout
    s = read_series(hop_tlog)
    t, rpm = s.arrays("rotor")
    span = t[-1] - t[0]
    assert span > 20.0 and abs(len(t) - (10.0 * span + 1)) <= 2       # 10 Hz of simulated time
    assert s.rpm_max == 6000.0 and 3000.0 < rpm.max() <= 6000.0
    esc = {}
    for _, m in read_tlog(hop_tlog):
        if m.get_type() == "ESC_STATUS":
            esc.setdefault(m.time_usec, [0] * 8)[m.index:m.index + 4] = list(m.rpm)
    at = {round(x * 1e6): row for x, row in zip(t, rpm)}
    common = sorted(set(esc) & set(at))
    assert len(common) >= len(t) - 2
    diff = np.array([np.array(esc[k][:6]) - at[k] for k in common])
    assert np.abs(diff).max() <= 0.5 + 1e-6
