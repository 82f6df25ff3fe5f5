"""MAVLink result codes and command ids in words, for messages an operator reads.

    result_words(mv.MAV_RESULT_DENIED)            -> "denied (invalid parameters: retrying will not help)"
    mission_result_words(mv.MAV_MISSION_NO_SPACE) -> "no space (mission items exceed storage space)"
    command_name(400)                             -> "COMPONENT_ARM_DISARM"
"""

from __future__ import annotations

from protocol import mavlink_vamex as mv

MAV_RESULT_WORDS = {
    mv.MAV_RESULT_ACCEPTED: "accepted",
    mv.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected (valid, but not possible now: try again later)",
    mv.MAV_RESULT_DENIED: "denied (supported, but a parameter value is invalid: retrying will not help)",
    mv.MAV_RESULT_UNSUPPORTED: "unsupported (the vehicle does not know this command)",
    mv.MAV_RESULT_FAILED: "failed (valid, but execution failed)",
    mv.MAV_RESULT_IN_PROGRESS: "in progress",
    6: "cancelled",  # MAV_RESULT_CANCELLED (newer common.xml)
    mv.MAV_RESULT_COMMAND_LONG_ONLY: "only accepted as COMMAND_LONG",
    mv.MAV_RESULT_COMMAND_INT_ONLY: "only accepted as COMMAND_INT",
    10: "unsupported coordinate frame",  # MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME (newer)
}

MAV_MISSION_RESULT_WORDS = {
    mv.MAV_MISSION_ACCEPTED: "accepted",
    mv.MAV_MISSION_ERROR: "error (generic error, or not accepting mission commands now)",
    mv.MAV_MISSION_UNSUPPORTED_FRAME: "unsupported frame (coordinate frame is not supported)",
    mv.MAV_MISSION_UNSUPPORTED: "unsupported (a mission command is not supported)",
    mv.MAV_MISSION_NO_SPACE: "no space (mission items exceed storage space)",
    mv.MAV_MISSION_INVALID: "invalid (one of the parameters has an invalid value)",
    mv.MAV_MISSION_INVALID_PARAM1: "invalid param1",
    mv.MAV_MISSION_INVALID_PARAM2: "invalid param2",
    mv.MAV_MISSION_INVALID_PARAM3: "invalid param3",
    mv.MAV_MISSION_INVALID_PARAM4: "invalid param4",
    mv.MAV_MISSION_INVALID_PARAM5_X: "invalid x / param5",
    mv.MAV_MISSION_INVALID_PARAM6_Y: "invalid y / param6",
    mv.MAV_MISSION_INVALID_PARAM7: "invalid z / param7",
    mv.MAV_MISSION_INVALID_SEQUENCE: "invalid sequence (mission item received out of sequence)",
    mv.MAV_MISSION_DENIED: "denied (not accepting mission commands from this ground station)",
    mv.MAV_MISSION_OPERATION_CANCELLED: "operation cancelled",
}

MAV_PARAM_ERROR_WORDS = {
    1: "does not exist",
    2: "value out of range",
    3: "permission denied",
    4: "component not found",
    5: "read-only",
}


def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = mv.enums.get(enum, {}).get(value)
    return entry.name.replace(prefix, "") if entry is not None else str(value)


def result_name(result: int) -> str:
    return _enum_name("MAV_RESULT", result, "MAV_RESULT_")


def result_words(result: int) -> str:
    return MAV_RESULT_WORDS.get(result, f"unknown result {result}")


def mission_result_name(result: int) -> str:
    return _enum_name("MAV_MISSION_RESULT", result, "MAV_MISSION_")


def mission_result_words(result: int) -> str:
    return MAV_MISSION_RESULT_WORDS.get(result, f"unknown mission result {result}")


def param_error_words(error: int) -> str:
    return MAV_PARAM_ERROR_WORDS.get(error, f"error {error}")


def command_name(command: int) -> str:
    return _enum_name("MAV_CMD", command, "MAV_CMD_")


def message_name(msg_id: int) -> str:
    cls = mv.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else str(msg_id)
