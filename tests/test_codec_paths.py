"""vamex-sim and vamex-fsw --codec: the compiled step datagrams fly exactly what the codec's
messages fly (issue 12); --spin-us: spinning before blocking changes when a wait returns, never a
number. The short hop on the estimator, so that every sensor value the flight software decodes
steers the vehicle: the truth logs must be equal bit for bit."""
import re
import subprocess

import numpy as np
import pytest

from pathlib import Path

from sitl.processes import console, free_udp_port

ROOT = Path(__file__).resolve().parent.parent

END_S = 8.0


def _flight(tmp, codec: str, *extra: str) -> dict:
    """One flight of both programs over UDP; extra: flags given to both."""
    port = free_udp_port()
    truth = tmp / f"truth_{codec}{'_'.join(extra)}.npz"
    sim = subprocess.Popen(console("vamex-sim") + [
        "--connect", f"udpin:127.0.0.1:{port}", "--speed", "0", "--end-time", str(END_S), "--truth-log", str(truth),
        "--progress", "0", "--wait", "120", "--codec", codec, *extra], stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    fsw = subprocess.Popen(console("vamex-fsw") + [
        "--navigation", "estimator", "--sim", f"udpout:127.0.0.1:{port}", "--gcs", "none",
        "--mission", str(ROOT / "missions" / "short_hop.plan"), "--autostart", "--quiet", "--stats",
        "--duration", "200", "--codec", codec, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        sim_out, _ = sim.communicate(timeout=240)
        fsw.terminate()
        _, fsw_err = fsw.communicate(timeout=30)
    finally:
        for p in (sim, fsw):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert sim.returncode == 0, sim_out[-3000:]
    return {"truth": dict(np.load(truth)), "sim": sim_out, "fsw": fsw_err}


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> dict:
    """The defaults: compiled step datagrams, the default spin."""
    return _flight(tmp_path_factory.mktemp("compiled"), "compiled")


def test_compiled_and_codec_paths_fly_the_same(tmp_path, compiled):
    python = _flight(tmp_path, "python")
    n = int(END_S * 250)
    for run in (python, compiled):
        assert run["truth"]["x"].shape[0] == n
    for key in ("x", "u_c", "wind"):
        np.testing.assert_array_equal(compiled["truth"][key], python["truth"][key])
    # it flew: armed and climbing on its own estimate
    assert compiled["truth"]["x"][-1, 2] < compiled["truth"]["x"][0, 2] - 0.5
    # the flight software took the compiled path for every step but the first (it carries
    # HIL_ACTUATOR_SCALE), the codec path for none; the simulator's codec time shows which it ran
    whole = {c: re.search(r"steps decoded whole \(compiled\) (\d+) of (\d+)", run["fsw"])
             for c, run in (("python", python), ("compiled", compiled))}
    assert whole["python"] and int(whole["python"].group(1)) == 0, python["fsw"][-2000:]
    assert whole["compiled"] and int(whole["compiled"].group(1)) == int(whole["compiled"].group(2)) - 1 >= n - 1
    assert "sensor_codec 0.000 s" in compiled["sim"] and "sensor_codec 0.000 s" not in python["sim"]
    # the simulator took every answer from its raw datagram on compiled, none on python
    taken = {c: re.search(r"answers taken whole (\d+)", run["sim"]) for c, run in (("python", python),
                                                                                ("compiled", compiled))}
    assert taken["python"] and int(taken["python"].group(1)) == 0
    assert taken["compiled"] and int(taken["compiled"].group(1)) == n


def _spin(output: str, who: str) -> tuple[float, int, int]:
    m = re.search(r"spin before block\s+([0-9.]+) us: (\d+) waits spun, (\d+) answered within it", output)
    assert m, f"{who}: {output[-2000:]}"
    return float(m.group(1)), int(m.group(2)), int(m.group(3))


def test_spin_off_and_the_default_spin_fly_the_same(tmp_path, compiled):
    off = _flight(tmp_path, "compiled", "--spin-us", "0")
    for key in ("x", "u_c", "wind"):
        np.testing.assert_array_equal(off["truth"][key], compiled["truth"][key])
    # the default spun on both sides (each wait for an answer, until the back-off); 0 never did
    for who in ("sim", "fsw"):
        budget, spins, _ = _spin(compiled[who], who)
        assert budget == 200.0 and spins > 0, compiled[who][-2000:]
        assert _spin(off[who], who) == (0.0, 0, 0)
