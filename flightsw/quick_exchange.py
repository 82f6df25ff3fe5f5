"""vamex-fsw's ordinary exchange in one compiled call: decode, command, answer frame (issue 12).

On truth navigation, in flight on the trajectory generator, the answer to a state depends only on
the state's truth numbers and on what the autopilot knew before the state came: the position
command (the generator's output, evaluated after the last answer), the period and the armed flag
(Autopilot.quick_time). ``quick_exchange_into`` therefore decodes the step datagram
(protocol/hot_decode.decode_step_into), runs the control step on its truth
(autopilot.command_from_into) and frames the HIL_ACTUATOR_CONTROLS answer, in one call; the
shell sends it, and only then does the autopilot's bookkeeping (Autopilot.quick_answered), the
assembler's (hot_decode.whole_step_closed), the navigator's step and telemetry.

What it cannot answer it leaves as the two-call path would find it: a datagram it declines is
untouched (negative status), one for another time or with a truth fault is only decoded
(Q_DECODED), and a command that is not finite is left to the autopilot's bad-output rule
(Q_COMMANDED). tests/test_fsw_step_truth.py flies it beside Autopilot.step.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from flightsw.autopilot import command_from_into
from protocol import mavlink_vamex as mv
from protocol import sensor_frame as F
from protocol.codec import LOCKSTEP_FLAG
from protocol.hot_decode import I_TIME, I_TRUTH, N_INFO, N_TRUTH, decode_step_into, whole_step_closed, whole_step_inputs
from protocol.hot_encode import _x25

_ID = mv.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_CRC_EXTRA = mv.MAVLink_hil_actuator_controls_message.crc_extra
ANSWER_BYTES = 12 + 81          # one unsigned MAVLink 2 frame of HIL_ACTUATOR_CONTROLS, at most

# statuses of quick_exchange_into (below 0: decode_step_into's, the datagram declined)
Q_DECODED, Q_COMMANDED, Q_ANSWERED = 0, 1, 2
# hdr[] of quick_exchange_into: what it reads (the answer's time, flag, sequence number and ids)
# and writes (the answer's length)
H_TIME, H_FLAG, H_SEQ, H_SYSID, H_COMPID, H_LENGTH, N_HDR = range(7)


@njit(cache=True)
def answer_frame_into(buf, t_us, c6, flag, seq, sysid, compid, f32):
    """HIL_ACTUATOR_CONTROLS(time_usec t_us, controls c6 then ten zeros, mode flag, flags the
    lockstep bit) as one unsigned MAVLink 2 frame into buf: hot_codec.encode_frame's bytes.
    Returns its length. c6 holds float32 values (command_step_into rounds them)."""
    p = 10
    for k in range(8):                                   # time_usec, uint64
        buf[p + k] = (t_us >> (8 * k)) & 0xFF
    p += 8
    for k in range(8):                                   # flags, uint64
        buf[p + k] = (LOCKSTEP_FLAG >> (8 * k)) & 0xFF
    p += 8
    bits = f32.view(np.uint32)
    for i in range(16):                                  # controls, float32[16]
        f32[0] = c6[i] if i < 6 else 0.0
        w = bits[0]
        for k in range(4):
            buf[p + k] = (w >> np.uint32(8 * k)) & np.uint32(0xFF)
        p += 4
    buf[p] = flag                                        # mode, uint8
    end = p + 1
    while end > 11 and buf[end - 1] == 0:                # MAVLink 2 drops trailing zeros, keeps one byte
        end -= 1
    buf[0] = 0xFD
    buf[1] = end - 10
    buf[2] = 0
    buf[3] = 0
    buf[4] = seq & 0xFF
    buf[5] = sysid
    buf[6] = compid
    buf[7] = _ID & 0xFF
    buf[8] = (_ID >> 8) & 0xFF
    buf[9] = (_ID >> 16) & 0xFF
    crc = _x25(buf, 1, end, _CRC_EXTRA)
    buf[end] = crc & 0xFF
    buf[end + 1] = crc >> 8
    return end + 2


@njit(cache=True, error_model="numpy")
def quick_exchange_into(data, sysid, period_us, last_closed, period_seen, frame, info, g, truth, x, p, meas, r_c,
                        yaw_rate_c, dt, w2, u, sig, c6, buf, hdr, f32):
    """decode_step_into, then, for the state of time hdr[H_TIME] with good truth numbers,
    command_from_into on them, then the answer frame into buf (length hdr[H_LENGTH]): Q_ANSWERED.
    Q_COMMANDED: the command was not finite (no frame); Q_DECODED: decoded only; below 0: declined."""
    status = decode_step_into(data, sysid, period_us, last_closed, period_seen, frame, info, g, truth)
    if status != 0:
        return status
    t = info[I_TIME]
    if t != hdr[H_TIME] or info[I_TRUTH] == 0 or (last_closed >= 0 and t <= last_closed):
        return Q_DECODED
    if not command_from_into(truth, x, p, meas, r_c, yaw_rate_c, dt, w2, u, sig, c6):
        return Q_COMMANDED
    hdr[H_LENGTH] = answer_frame_into(buf, t, c6, hdr[H_FLAG], hdr[H_SEQ], hdr[H_SYSID], hdr[H_COMPID], f32)
    return Q_ANSWERED


class QuickExchange:
    """The buffers of quick_exchange_into, and the call with the assembler's and the
    autopilot's arrays."""

    def __init__(self) -> None:
        self.buf = np.zeros(ANSWER_BYTES, dtype=np.uint8)
        self.hdr = np.zeros(N_HDR, dtype=np.int64)
        self.r_c = np.zeros(3)          # the peeked position command (the autopilot's r_c is set after)
        self.f32 = np.zeros(1, np.float32)

    def run(self, data: bytes, fa, sysid: int, ap, t_quick, flag: int, seq: int, src_system: int, compid: int):
        """(status, frame, info) for the datagram of system sysid, or None (declined before the
        call: nothing done). t_quick: Autopilot.quick_time() (None: decode only); flag: its
        quick_flag(); seq, src_system, compid: the answer frame's sequence number and ids."""
        args = whole_step_inputs(fa, data)
        if args is None:
            return None
        data_u8, period, last, seen = args
        hdr = self.hdr
        if t_quick is None:
            hdr[H_TIME] = -1                 # no state has this time: decoded only
        else:
            hdr[H_TIME] = t_quick
            rc = self.r_c
            rc[0], rc[1], rc[2] = ap.quick_position()
        hdr[H_FLAG], hdr[H_SEQ], hdr[H_SYSID], hdr[H_COMPID] = flag, seq, src_system, compid
        frame = np.empty(F.N_FRAME)
        info = fa._whole_info
        fa.truth_ok = False
        status = quick_exchange_into(data_u8, sysid, period, last, seen, frame, info, fa.truth_geodesy, fa.truth,
                                     ap.x, ap.p, ap.meas, self.r_c, float(ap.yaw_rate_c), ap.period_us * 1e-6,
                                     float(ap.w2), ap.u, ap.sig, ap._c6, self.buf, hdr, self.f32)
        return status, frame, info

    def answer(self) -> bytes:
        return self.buf[:self.hdr[H_LENGTH]].tobytes()


assert N_INFO > max(I_TIME, I_TRUTH) and N_TRUTH == 19
