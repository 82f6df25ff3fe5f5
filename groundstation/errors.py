"""Ground-station errors and the process exit codes they map to.

Every failure the operator can meet is one of these, carrying the sentence that is printed and
the exit code of ``vamex-gcs``:

    0  success
    1  the vehicle answered and refused or failed (MAV_RESULT / MAV_MISSION_RESULT not accepted,
       a parameter that did not take its value, a mission that ended early)
    2  wrong command line (argparse's convention)
    3  a bad file: mission file, parameter file or tlog (nothing was sent to the vehicle)
    4  no answer in time: vehicle not there, or a protocol exchange timed out
    130 interrupted (Ctrl-C)
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_REJECTED = 1
EXIT_USAGE = 2
EXIT_BAD_FILE = 3
EXIT_TIMEOUT = 4
EXIT_INTERRUPTED = 130


class GcsError(Exception):
    """Base class: str(err) is the message for the operator, exit_code the process exit code."""

    exit_code = EXIT_REJECTED


class Rejected(GcsError):
    """The vehicle answered, and the answer was no (or the result could not be verified)."""

    exit_code = EXIT_REJECTED


class BadFile(GcsError):
    """A file given by the operator cannot be used (message names file, item/line, fault)."""

    exit_code = EXIT_BAD_FILE


class NoAnswer(GcsError):
    """Nothing (valid) came back in time."""

    exit_code = EXIT_TIMEOUT


class VehicleNotFound(NoAnswer):
    """No heartbeat of the requested vehicle within the timeout."""


class LinkLost(NoAnswer):
    """The vehicle's heartbeat stopped during an operation."""
