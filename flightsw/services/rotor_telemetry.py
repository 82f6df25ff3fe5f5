"""Rotor telemetry as PX4 streams it: ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS (pure).

All three are built from the rotor commands of the autopilot's last answer to the simulator,
controls[i] = (omega_c,i / omega_max)^2 in [0, 1] (the dialect's one definition, the
HIL_ACTUATOR_CONTROLS the simulator flew with, float32), stamped with that answer's time_usec
(simulated time). docs/processes.md, "Rotor telemetry":

* ACTUATOR_OUTPUT_STATUS: active = the number of outputs (6, as PX4 fills it with noutputs),
  actuator[0..5] = controls[0..5] unchanged, the rest 0; a log's reader turns them into rotor
  speeds as it does HIL_ACTUATOR_CONTROLS (HIL_ACTUATOR_SCALE's rpm_max);
* SERVO_OUTPUT_RAW: PWM in microseconds as PX4's output module maps a motor's normalised output
  onto [PWM_MAIN_MIN, PWM_MAIN_MAX] = [1000, 2000] us (linear; controls is the thrust fraction,
  which is PX4's motor output with THR_MDL_FAC = 0), and PWM_MAIN_DIS = 900 us while disarmed;
  servo7..16 (no output) 0;
* ESC_STATUS: rpm[i] = omega_c,i in rpm = rpm_max sqrt(controls[i]), rounded: the speed COMMAND
  (eq. 40), not a measurement, because no message of the simulator carries the plant's rotor
  speeds omega_i (HIL_SENSOR holds the IMU and barometer only); the plant's rotors follow it
  through the PT1 of eq. (39) (t_PT1 = 50 ms). Four ESCs per message (common.xml), so two
  messages per period (index 0 and 4); voltage and current are not modelled: NaN.
"""
from __future__ import annotations

import math

from protocol import mavlink_vamex as mav

PWM_MIN_US = 1000        # PX4 PWM_MAIN_MINn default
PWM_MAX_US = 2000        # PX4 PWM_MAIN_MAXn default
PWM_DISARMED_US = 900    # PX4 PWM_MAIN_DISn default
ESC_PER_MESSAGE = 4      # ESC_STATUS rpm[4]
N_ACTUATOR = 32          # ACTUATOR_OUTPUT_STATUS actuator[32]
N_SERVO = 16             # SERVO_OUTPUT_RAW servo1..16_raw
_NAN4 = [math.nan] * ESC_PER_MESSAGE


def _clip01(c: float) -> float:
    return min(max(float(c), 0.0), 1.0)


def pwm_us(c: float, armed: bool) -> int:
    """PX4's PWM of a normalised motor output c in [0, 1]; the disarmed value when disarmed."""
    if not armed:
        return PWM_DISARMED_US
    return int(round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * _clip01(c)))


def command_rpm(c: float, rpm_max: float) -> int:
    """omega_c,i [rpm] of controls[i] = (omega_c,i / omega_max)^2 (the dialect's definition)."""
    return int(round(rpm_max * math.sqrt(_clip01(c))))


def actuator_output_status(t_us: int, controls, n_rotors: int):
    act = [float(c) for c in controls[:n_rotors]] + [0.0] * (N_ACTUATOR - n_rotors)
    return mav.MAVLink_actuator_output_status_message(t_us, n_rotors, act)


def servo_output_raw(t_us: int, controls, n_rotors: int, armed: bool):
    raw = [pwm_us(c, armed) for c in controls[:n_rotors]] + [0] * (N_SERVO - n_rotors)
    # time_usec is uint32 here (wraps after 71 min), port 0 = MAIN outputs 1..8
    return mav.MAVLink_servo_output_raw_message(t_us & 0xFFFFFFFF, 0, *raw)


def esc_status(t_us: int, controls, n_rotors: int, rpm_max: float) -> list:
    """ESC_STATUS messages of rotors 1..n_rotors, four per message (index 0, 4, ...)."""
    out = []
    for first in range(0, n_rotors, ESC_PER_MESSAGE):
        n = min(ESC_PER_MESSAGE, n_rotors - first)
        rpm = [command_rpm(c, rpm_max) for c in controls[first:first + n]] + [0] * (ESC_PER_MESSAGE - n)
        out.append(mav.MAVLink_esc_status_message(first, t_us, rpm, _NAN4, _NAN4))
    return out
