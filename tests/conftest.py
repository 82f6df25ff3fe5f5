import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The order is random (pytest-randomly): print the seed at the end, beside the failures, so
    that a failing order can be replayed with --randomly-seed=N (-p no:randomly: file order)."""
    seed = getattr(config.option, "randomly_seed", None)
    if isinstance(seed, int) and config.pluginmanager.hasplugin("randomly"):
        terminalreporter.write_line(f"random test order: replay with --randomly-seed={seed}")


@pytest.fixture(scope="session")
def hop_tlog(tmp_path_factory):
    """A tlog of the short hop flown by the real vamex-sim and vamex-fsw (lockstep on zenoh, as
    fast as they go), recorded by `vamex-gcs --tlog ... fly` WITHOUT --hil-tap: what a ground
    station gets from the vehicle alone. Shared by the rotor-telemetry and Foxglove tests."""
    from tests.test_gcs_support import run_gcs, sim_fsw_stack

    d = tmp_path_factory.mktemp("hop-tlog")
    tlog = d / "hop.tlog"
    with sim_fsw_stack(d / "logs", speed=0.0) as stack:
        r = run_gcs("--connect", stack.gcs_url, "--timeout", "90", "--tlog", tlog, "fly",
                    ROOT / "missions" / "short_hop.plan", "--max-time", "60", "--no-progress", timeout=180)
        assert r.returncode == 0, r.output + stack.log_tail()
    return tlog
