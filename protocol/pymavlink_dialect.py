"""Our dialect for pymavlink's own tools: `python -m protocol.pymavlink_dialect [install|check]`.

pymavlink's command-line tools (mavlogdump.py, mavgraph.py, MAVProxy's --dialect) load a dialect
only as a module of their own package, pymavlink.dialects.v20.<name> (v10 with --mav10). This
writes protocol/mavlink_vamex.py there as `vamex` in both folders, so that

    mavlogdump.py --dialect vamex FLIGHT.tlog

decodes every message we send (ROPE_STATE, BEACON_RANGES, ROPE_SENSOR, SENSOR_STEP,
HIL_ACTUATOR_SCALE, and ESC_STATUS, which pymavlink's common.xml lacks, besides the common set)
instead of showing UNKNOWN_61000. scripts/setup.sh
runs `install` in the project's venv; it rewrites the files only when they differ (a new pymavlink
or a changed dialect), and `check` says whether they are current (exit 1 if not). In Python,
protocol.tlog.use_with_pymavlink() registers the module without writing anything.
"""
from __future__ import annotations

import sys
from pathlib import Path

NAME = "vamex"
SOURCE = Path(__file__).resolve().parent / "mavlink_vamex.py"


def targets() -> list[Path]:
    """Where pymavlink looks for the dialect (its v20 and v10 dialect folders)."""
    import pymavlink.dialects.v10 as v10
    import pymavlink.dialects.v20 as v20
    return [Path(pkg.__file__).resolve().parent / f"{NAME}.py" for pkg in (v20, v10)]


def current() -> bool:
    text = SOURCE.read_bytes()
    return all(t.exists() and t.read_bytes() == text for t in targets())


def install() -> list[Path]:
    """Write the dialect where it differs; returns the files written."""
    text = SOURCE.read_bytes()
    written = []
    for t in targets():
        if not (t.exists() and t.read_bytes() == text):
            t.write_bytes(text)
            written.append(t)
    return written


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["install"]:
        try:
            install()
        except OSError as exc:
            print(f"pymavlink_dialect: cannot write the {NAME} dialect into pymavlink: {exc}", file=sys.stderr)
            return 1
        return 0
    if argv == ["check"]:
        ok = current()
        print(f"the {NAME} dialect in pymavlink is {'current' if ok else 'missing or stale'}: "
              f"{', '.join(str(t) for t in targets())}")
        return 0 if ok else 1
    print("usage: python -m protocol.pymavlink_dialect install|check", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
