"""The simulator's compiled take of the flight software's ordinary answer (issue 12).

vamex-sim waits at every exchange for one HIL_ACTUATOR_CONTROLS for t_k. ``controls_into``
reads it from the raw datagram inside the simulator's compiled exchange call
(simulator/lockstep.py, ``exchange_into``), so that taking the answer, the plant's step and the
encoding of the next state are one call. It accepts only what Lockstep.take_answer and
_take_controls would accept without counting anything: the datagram is exactly one unsigned
MAVLink 2 HIL_ACTUATOR_CONTROLS frame with a good CRC, from the vehicle's system, for t_k, with
the lockstep flag, and controls[0..5] in [0, 1]. Then the command is written as
codec.rotor_commands decodes it (float32 value times omega_max^2, zero when not armed).
Anything else is declined with nothing written, and the Python path decides and counts as before.
tests/test_sim_take_answer.py compares it with take_answer over ordinary and spoiled answers.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from protocol import codec
from protocol import mavlink_vamex as mv
from protocol.hot_codec import LAYOUTS
from protocol.hot_encode import _x25

_ID = mv.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_CRC_EXTRA = mv.MAVLink_hil_actuator_controls_message.crc_extra
_SIZE = LAYOUTS[_ID].struct.size            # 81: time_usec u64, flags u64, controls f32[16], mode u8
assert LAYOUTS[_ID].struct.format == "<QQ16fB"
_LOCKSTEP = codec.LOCKSTEP_FLAG
_ARMED = mv.MAV_MODE_FLAG_SAFETY_ARMED
N_ROTORS = codec.N_ROTORS

ARMED, DISARMED, DECLINED = 1, 0, -1


@njit(cache=True)
def _u64(data, pos, plen):
    """The little-endian uint64 at payload offset pos (bytes past plen read as the zeros
    MAVLink 2 trimmed), as an int64 bit pattern."""
    w = np.uint64(0)
    for k in range(8):
        i = pos + k
        b = data[10 + i] if i < plen else 0
        w |= np.uint64(b) << np.uint64(8 * k)
    return w


@njit(cache=True)
def _f32_at(data, pos, plen, f32):
    """The little-endian float32 at payload offset pos, as a float (trimmed bytes read as 0)."""
    w = np.uint32(0)
    for k in range(4):
        i = pos + k
        b = data[10 + i] if i < plen else 0
        w |= np.uint32(b) << np.uint32(8 * k)
    f32.view(np.uint32)[0] = w
    return float(f32[0])


@njit(cache=True)
def controls_into(data, vehicle_id, t_us, w2, u, f32):
    """The answer for t_us in the datagram data (bytes or uint8 array) into u (6 rotor commands,
    rad^2/s^2): ARMED, DISARMED (u zeroed), or DECLINED (u untouched). w2: omega_max^2; f32:
    float32 scratch of 1."""
    n = len(data)
    if n < 12 or data[0] != 0xFD or data[2] != 0:
        return DECLINED
    plen = data[1]
    if n != plen + 12 or plen > _SIZE:
        return DECLINED
    if data[7] != (_ID & 0xFF) or data[8] != ((_ID >> 8) & 0xFF) or data[9] != (_ID >> 16):
        return DECLINED
    crc = _x25(data, 1, n - 2, _CRC_EXTRA)
    if data[n - 2] != (crc & 0xFF) or data[n - 1] != (crc >> 8):
        return DECLINED
    if data[5] != vehicle_id:
        return DECLINED
    if t_us < 0 or _u64(data, 0, plen) != np.uint64(t_us):
        return DECLINED
    if not _u64(data, 8, plen) & np.uint64(_LOCKSTEP):
        return DECLINED
    for r in range(N_ROTORS):
        v = _f32_at(data, 16 + 4 * r, plen, f32)
        if not (0.0 <= v <= 1.0):               # NaN fails the test too, as in rotor_commands
            return DECLINED
    mode = data[10 + 80] if 80 < plen else 0
    if not mode & _ARMED:
        for r in range(N_ROTORS):
            u[r] = 0.0
        return DISARMED
    for r in range(N_ROTORS):
        u[r] = _f32_at(data, 16 + 4 * r, plen, f32) * w2
    return ARMED
