"""Every flag of every console script does what its --help says (issue 10, item 6).

The flags are read from each program's --help (every vamex-gcs command's too), and each one must
be listed in FLAG_TESTS with the test that runs it and asserts its documented effect: a flag
added without a test fails test_every_documented_flag_has_a_test. Flags whose effect an older
test already asserts point there; the others are run here, sharing processes where they can:
one simulator + flight-software flight over UDP at --speed 0 carries most of their flags.
"""
from __future__ import annotations

import ast
import contextlib
import io
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol.tlog import read_tlog
from sitl.processes import free_udp_port

from test_gcs_support import ROOT, mock_vehicle_process, new_bus, run_gcs

TESTS = Path(__file__).resolve().parent
SHORT_HOP = ROOT / "missions" / "short_hop.plan"
HERE = "test_cli_flags.py"


def console(program: str) -> list[str]:
    """The installed console script, as a user runs it."""
    return [str(Path(sys.executable).parent / program)]

# (program, command or "", flag) -> "file::test" that runs the flag and asserts its effect
FLAG_TESTS: dict[tuple[str, str, str], str] = {}


def _covers(test: str, program: str, flags: str, command: str = "") -> None:
    for flag in flags.split():
        FLAG_TESTS[(program, command, flag)] = test


# --- vamex-plant-demo, vamex-results, vamex-sitl ------------------------------------------------
_covers(f"{HERE}::test_plant_demo_vehicle_file", "vamex-plant-demo", "--vehicle")
_covers(f"{HERE}::test_results_only_main_default_out_json_control_rate_progress", "vamex-results",
        "--out --json --control-rate --only-main --no-progress")
_covers(f"{HERE}::test_sitl_flags", "vamex-sitl",
        "--mission --augmentation --rate --speed --vehicle-id --out --no-plots --navigation --sim-link")
_covers(f"{HERE}::test_sitl_timeout_gives_up_the_flight", "vamex-sitl", "--timeout")
# --- vamex-sim, vamex-fsw -------------------------------------------------------------------------
_covers(f"{HERE}::test_sim_and_fsw_flags_in_one_flight", "vamex-sim",
        "--vehicle-id --connect --vehicle --rate --end-time --wind --turbulence --seed --truth-log "
        "--summary-json --progress")
_covers("test_sim_process.py::test_speed_two_paces_simulated_time_at_twice_the_wall_clock", "vamex-sim", "--speed")
_covers("test_sim_lockstep_sensors.py::test_sensors_off_seed_and_directory", "vamex-sim",
        "--sensors --sensor-seed --sensor-dir")
_covers("test_sim_process.py::test_no_flight_software_is_a_clear_error", "vamex-sim", "--wait")
_covers("test_sitl_scenario.py::test_vamex_sim_flies_a_scenario_file_and_refuses_a_bad_one", "vamex-sim", "--scenario")
_covers("test_sim_process.py::test_dropped_answer_is_resent_and_the_trajectory_is_unchanged", "vamex-sim", "--resend")
_covers("test_sim_process.py::test_flight_software_that_stops_answering_is_detected", "vamex-sim", "--peer-timeout")
_covers(f"{HERE}::test_sim_and_fsw_flags_in_one_flight", "vamex-fsw",
        "--vehicle-id --sim --gcs --rate --mission --autostart --augmentation --controller --config --stats")
_covers(f"{HERE}::test_fsw_quiet_and_duration", "vamex-fsw", "--quiet --duration")
_covers("test_codec_paths.py::test_compiled_and_codec_paths_fly_the_same", "vamex-fsw", "--codec")
_covers("test_gcs_foxglove.py::test_monitor_serves_the_flight_live_over_the_foxglove_websocket_protocol",
        "vamex-gcs", "--foxglove --foxglove-host --vehicle-file", "monitor")
_covers("test_codec_paths.py::test_compiled_and_codec_paths_fly_the_same", "vamex-sim", "--codec")
_covers("test_codec_paths.py::test_spin_off_and_the_default_spin_fly_the_same", "vamex-sim", "--spin-us")
_covers("test_codec_paths.py::test_spin_off_and_the_default_spin_fly_the_same", "vamex-fsw", "--spin-us")
_covers("test_e2e_estimator.py::test_the_hop_flown_on_the_estimate_over_udp", "vamex-fsw", "--navigation")
_covers("test_e2e_estimator.py::test_nav_and_balloon_files_are_read", "vamex-fsw", "--nav-config --balloon-estimator")
_covers("test_fsw_signing.py::test_without_the_key_telemetry_and_reads_flow_but_commands_and_writes_are_refused",
        "vamex-fsw", "--gcs-key")
# --- vamex-gcs: the options of every command ----------------------------------------------------
GCS_COMMANDS = ("upload", "download", "clear", "arm", "disarm", "takeoff", "start", "hold", "land", "mode",
                "param", "monitor", "record", "plot", "fly", "check", "keygen")
CONNECTION = "--connect --vehicle --timeout --tlog --hil-tap --key -q --quiet"
OFFLINE = ("plot", "check", "keygen")
for _c in ("",) + tuple(c for c in GCS_COMMANDS if c not in OFFLINE):
    _covers(f"{HERE}::test_gcs_vehicle_timeout_tlog_quiet", "vamex-gcs", "--connect --vehicle --timeout --tlog -q --quiet", _c)
    _covers("test_gcs_e2e.py::test_monitor_and_record_with_the_hil_tap", "vamex-gcs", "--hil-tap", _c)
    _covers("test_fsw_signing.py::test_with_the_key_vamex_gcs_sets_a_parameter_uploads_and_arms", "vamex-gcs", "--key", _c)
for _c in ("upload", "fly", "check"):
    _covers("test_gcs_mission_files.py::test_configured_limits_apply", "vamex-gcs", "--max-radius --max-alt", _c)
    _covers(f"{HERE}::test_gcs_min_alt", "vamex-gcs", "--min-alt", _c)
_covers("test_gcs_cli.py::test_upload_verify_download_both_formats_and_clear", "vamex-gcs", "--verify", "upload")
_covers(f"{HERE}::test_gcs_arm_disarm_force_and_start_first", "vamex-gcs", "--force", "arm")
_covers(f"{HERE}::test_gcs_arm_disarm_force_and_start_first", "vamex-gcs", "--force", "disarm")
_covers(f"{HERE}::test_gcs_arm_disarm_force_and_start_first", "vamex-gcs", "--first", "start")
_covers(f"{HERE}::test_gcs_keygen_force", "vamex-gcs", "--force", "keygen")
_covers("test_gcs_cli.py::test_monitor_record_plot", "vamex-gcs", "--duration --interval --once", "monitor")
_covers("test_gcs_cli.py::test_monitor_record_plot", "vamex-gcs", "--duration", "record")
_covers("test_gcs_cli.py::test_monitor_record_plot", "vamex-gcs", "-o", "plot")
_covers(f"{HERE}::test_gcs_plot_system_and_fly_no_progress", "vamex-gcs", "--output", "plot")
_covers(f"{HERE}::test_gcs_plot_system_and_fly_no_progress", "vamex-gcs", "--system", "plot")
_covers(f"{HERE}::test_gcs_plot_system_and_fly_no_progress", "vamex-gcs", "--no-progress", "fly")
_covers("test_gcs_e2e.py::test_fly_short_hop_then_plot", "vamex-gcs", "--max-time", "fly")


# --- the registry against the programs' --help ----------------------------------------------------
def _help(parser, argv) -> str:
    """--help of a parser (no main(): the programs' mains install signal handlers)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        parser.parse_args(argv + ["--help"])
    assert exc.value.code == 0
    return out.getvalue()


def _main_help(main) -> str:
    """--help of a main() that builds its parser inline (and installs no signal handler first)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    return out.getvalue()


def _console_help(program: str) -> str:
    p = subprocess.run(console(program) + ["--help"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return p.stdout


def _options(help_text: str) -> set[str]:
    """The option strings of an argparse --help (each line that starts an option's entry)."""
    opts = set()
    for line in help_text.splitlines():
        m = re.match(r"\s{2}(-[-\w]+(?:[ =][^,]+)?(?:, -[-\w]+(?:[ =][^,]+)?)*)\s*", line)
        if m:
            for part in m.group(1).split(", "):
                opts.add(part.split()[0].split("=")[0])
    return opts - {"-h", "--help"}


def documented_flags() -> set[tuple[str, str, str]]:
    from flightsw.process import build_parser as fsw
    from groundstation.cli import build_parser as gcs
    from simulator.process import build_parser as sim

    from simulator.demo import main as demo
    from sitl.results import main as results

    got = {("vamex-sitl", "", f) for f in _options(_console_help("vamex-sitl"))}  # its main sets signals
    for prog, main in (("vamex-plant-demo", demo), ("vamex-results", results)):
        got |= {(prog, "", f) for f in _options(_main_help(main))}
    for prog, parser in (("vamex-sim", sim), ("vamex-fsw", fsw)):
        got |= {(prog, "", f) for f in _options(_help(parser(), []))}
    got |= {("vamex-gcs", "", f) for f in _options(_help(gcs(), []))}
    for c in GCS_COMMANDS:
        got |= {("vamex-gcs", c, f) for f in _options(_help(gcs(), [c]))}
    for action in ("list", "get", "set", "save", "load"):
        got |= {("vamex-gcs", "param", f) for f in _options(_help(gcs(), ["param", action]))}
    return got


def test_every_documented_flag_has_a_test():
    flags = documented_flags()
    assert ("vamex-sim", "", "--end-time") in flags and ("vamex-gcs", "plot", "--system") in flags
    missing = sorted(flags - set(FLAG_TESTS))
    assert not missing, f"flags without a test in FLAG_TESTS: {missing}"
    stale = sorted(set(FLAG_TESTS) - flags)
    assert not stale, f"FLAG_TESTS lists flags that --help does not: {stale}"
    # each named test exists, and its module runs the flag
    for (prog, cmd, flag), where in FLAG_TESTS.items():
        fname, test = where.split("::")
        source = (TESTS / fname).read_text()
        names = {n.name for n in ast.walk(ast.parse(source)) if isinstance(n, ast.FunctionDef)}
        assert test in names, (prog, cmd, flag, where)
        assert f'"{flag}"' in source or f"'{flag}'" in source or f" {flag} " in source, (prog, cmd, flag, where)


def test_offline_commands_take_no_connection_options():
    """check, plot and keygen never connect, so their --help offers no link options."""
    from groundstation.cli import build_parser

    for c in OFFLINE:
        assert not {"--connect", "--tlog", "--key"} & _options(_help(build_parser(), [c])), c
    assert {"--connect", "--tlog", "--key"} <= _options(_help(build_parser(), ["upload"]))


# --- vamex-plant-demo -------------------------------------------------------------------------------
def _vehicle_with_rope(tmp_path: Path, length_m: float) -> Path:
    text = (ROOT / "vehicles" / "vamex_hexrotor.toml").read_text()
    assert "rest_length_m = 5.0 " in text
    path = tmp_path / "vehicle.toml"
    path.write_text(text.replace("rest_length_m = 5.0 ", f"rest_length_m = {length_m} "))
    return path


def test_plant_demo_vehicle_file(tmp_path, capsys):
    from simulator.demo import main as demo

    def rope_at_14_s(argv):
        assert demo(argv) == 0
        rows = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.split()[:1] == ["14.0"]]
        return float(rows[0][3])           # columns: t, z_R, z_Q, rope, T, gamma, rpm

    default = rope_at_14_s([])
    longer = rope_at_14_s(["--vehicle", str(_vehicle_with_rope(tmp_path, 7.0))])
    assert 5.0 <= default < 5.5 and 7.0 <= longer < 7.5     # the settled rope: rest length + stretch


# --- vamex-results ------------------------------------------------------------------------------------
def test_results_only_main_default_out_json_control_rate_progress(tmp_path, monkeypatch, capsys):
    from sitl.results import CONFIGS, main as results

    monkeypatch.chdir(tmp_path)
    assert results(["--only-main", "--control-rate", "250", "--json", "figs.json"]) == 0
    a = capsys.readouterr()
    page = tmp_path / "out" / "results.md"                  # the default --out, as README.md says
    assert "control 250 Hz" in page.read_text() and "flying" in a.err      # the tqdm bar
    pngs = sorted(p.name for p in (tmp_path / "out" / "figures").glob("*.png"))
    assert pngs == ["fig08_position.png", "fig09_position_error.png", "fig10_thrust_baseline.png",
                    "fig11_thrust_pca.png", "fig12_thrust_tva.png", "fig13_rope_angle.png"]
    figs = json.loads((tmp_path / "figs.json").read_text())
    assert sorted(figs) == sorted(CONFIGS)                  # only the three configurations

    assert results(["--only-main", "--out", str(tmp_path / "b" / "page.md"), "--no-progress"]) == 0
    b = capsys.readouterr()
    assert "flying" not in b.err
    other = (tmp_path / "b" / "page.md").read_text()
    assert "control 1000 Hz" in other and (tmp_path / "b" / "figures" / "fig13_rope_angle.png").exists()
    # the 250 Hz flights are other flights: the baseline's row differs
    row = [ln for ln in page.read_text().splitlines() if ln.startswith("| baseline")]
    assert row and row != [ln for ln in other.splitlines() if ln.startswith("| baseline")]

    with pytest.raises(SystemExit) as exc:                   # not a whole number of 1 ms steps
        results(["--only-main", "--control-rate", "300"])
    assert exc.value.code == 2 and "--control-rate 300" in capsys.readouterr().err


# --- vamex-sitl ----------------------------------------------------------------------------------------
def test_sitl_flags(tmp_path):
    out = tmp_path / "runs"
    p = subprocess.run(console("vamex-sitl") + [
        "--mission", str(SHORT_HOP), "--augmentation", "pca", "--rate", "100", "--speed", "10",
        "--vehicle-id", "4", "--out", str(out), "--no-plots", "--timeout", "300", "--navigation", "truth",
        "--sim-link", "zenoh"],
        capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "flying short_hop.plan with PCA" in p.stdout and "baseline" not in p.stdout   # one configuration
    assert sorted(x.name for x in out.iterdir()) == ["pca", "results.json"]
    (r,) = json.loads((out / "results.json").read_text())
    s = r["sim_summary"]
    assert r["mode"] == "pca" and s["vehicle_id"] == 4 and s["period_us"] == 10_000      # --rate 100
    assert r["sim_link"] == "zenoh" and s["link"].startswith("zenoh/")                  # not the default UDP
    # --navigation truth: the tlog's LOCAL_POSITION_NED is the forwarded truth, to the wire's rounding
    assert r["navigation"] == "truth" and r["figures"]["errors_against"] == "truth"
    assert r["figures"]["position_estimate_error_max_m"] < 0.01
    assert s["speed_target"] == 10.0 and s["realtime_factor"] <= 10.0 / (1 - 0.01)   # paced at 10x
    gcs_log = (out / "pca" / "gcs.log").read_text()
    assert "mission      short_hop.plan (4 items, 3 NAV)" in gcs_log    # not the default digital-8
    assert not list((out / "pca").glob("*.png"))           # --no-plots
    assert {m.get_srcSystem() for _, m in read_tlog(out / "pca" / "flight.tlog")} >= {4}


def test_sitl_timeout_gives_up_the_flight(tmp_path):
    p = subprocess.run(console("vamex-sitl") + [
        "--mission", str(SHORT_HOP), "--augmentation", "none", "--timeout", "0.5", "--no-plots",
        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert p.returncode == 1 and "vamex-gcs fly failed (exit 1)" in p.stderr, p.stdout + p.stderr
    assert "not complete after 0.5 s (--max-time)" in p.stderr


# --- vamex-sim and vamex-fsw: one flight over UDP carries most of their flags --------------------------
RATE_HZ = 100
END_S = 10.0
WIND = (0.0, 1.5, 0.0)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flags")
    vehicle = _vehicle_with_rope(tmp, 7.0)
    controller = tmp / "controller.toml"
    text = (ROOT / "vehicles" / "controller.toml").read_text()
    assert "K_v_1_s = [2.0, 2.0, 1.0]" in text
    controller.write_text(text.replace("K_v_1_s = [2.0, 2.0, 1.0]", "K_v_1_s = [2.25, 2.0, 1.0]"))
    config = tmp / "autopilot.toml"
    text = (ROOT / "vehicles" / "autopilot.toml").read_text()
    assert "disarm_preflight_s = 10.0" in text
    config.write_text(text.replace("disarm_preflight_s = 10.0", "disarm_preflight_s = 42.0"))
    hil, gcs_port = free_udp_port(), free_udp_port()
    truth, summary = tmp / "truth.npz", tmp / "summary.json"
    sim_err, fsw_err = open(tmp / "sim.err", "w"), open(tmp / "fsw.err", "w")
    sim = subprocess.Popen(console("vamex-sim") + [
        "--vehicle-id", "7", "--connect", f"udpin:127.0.0.1:{hil}", "--vehicle", str(vehicle),
        "--rate", str(RATE_HZ), "--speed", "0", "--end-time", str(END_S), "--wind", ",".join(map(str, WIND)),
        "--turbulence", "--seed", "3", "--truth-log", str(truth), "--summary-json", str(summary),
        "--progress", "0.05", "--wait", "120"], stdout=subprocess.PIPE, stderr=sim_err, text=True)
    fsw = subprocess.Popen(console("vamex-fsw") + ["--navigation", "truth", 
        "--vehicle-id", "7", "--sim", f"udpout:127.0.0.1:{hil}", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
        "--rate", str(RATE_HZ), "--mission", str(SHORT_HOP), "--autostart", "--augmentation", "tva",
        "--controller", str(controller), "--config", str(config), "--stats", "--duration", "300"],
        stdout=subprocess.DEVNULL, stderr=fsw_err, text=True)
    try:
        sim_out, _ = sim.communicate(timeout=300)
        # the flight software outlives the simulator: ask it for its parameters over --gcs
        params = tmp / "fsw.params"
        r = run_gcs("--connect", f"udpin:127.0.0.1:{gcs_port}", "--vehicle", "7", "--timeout", "30",
                    "param", "save", params, timeout=120)
        assert r.returncode == 0, r.output
        fsw.send_signal(signal.SIGTERM)
        fsw.wait(30)
    finally:
        for p in (sim, fsw):
            if p.poll() is None:
                p.kill()
                p.wait()
        sim_err.close()
        fsw_err.close()
    values = {}
    for line in params.read_text().splitlines():
        if line and not line.startswith("#"):
            _, _, name, value, _ = line.split("\t")
            values[name] = float(value)
    return {"sim_rc": sim.returncode, "sim_out": sim_out, "sim_err": (tmp / "sim.err").read_text(),
            "fsw_err": (tmp / "fsw.err").read_text(), "truth": dict(np.load(truth)),
            "summary": json.loads(summary.read_text()), "params": values}


def test_sim_and_fsw_flags_in_one_flight(flight):
    from simulator import state_layout as S
    from simulator.wind import Wind, WindConfig

    f, s, x = flight, flight["summary"], flight["truth"]["x"]
    assert f["sim_rc"] == 0, f["sim_err"][-3000:]
    # vamex-sim: --vehicle-id, --connect (UDP), --rate, --end-time, --summary-json, --truth-log
    assert s["vehicle_id"] == 7 and s["link"].startswith("udpin:127.0.0.1:")
    assert s["period_us"] == 1_000_000 // RATE_HZ and s["t_final_us"] == END_S * 1e6
    assert s["stop_reason"] == "end time reached"
    t = flight["truth"]["t_us"]
    assert np.all(np.diff(t) == 1_000_000 // RATE_HZ) and x.shape[0] == len(t)
    # --vehicle: the balloon, let go 19.8 m above, hangs on the file's 7 m rope (5 m by default:
    # 5.0..5.6 m once settled, tests/test_fsw_process.py)
    rope = np.linalg.norm(x[-1, S.RB:S.RB + 3] - x[-1, S.R:S.R + 3])
    assert 6.8 < rope < 8.0
    # --wind, --turbulence, --seed: the wind of the log is that steady wind plus the Dryden
    # turbulence of seed 3, sample for sample
    wind = flight["truth"]["wind"].reshape(-1, 3)
    ref = Wind(WindConfig(steady_ned_m_s=WIND, turbulence=True, seed=3), 1e-3)
    expect = np.array([ref.sample().copy() for _ in range(wind.shape[0])])
    np.testing.assert_array_equal(wind, expect)
    assert np.std(wind[:, 0]) > 0 and abs(np.mean(wind[:, 1]) - 1.5) < 1.0
    # --progress 0.05: progress lines on stderr while the lockstep runs
    assert re.search(r"^vamex-sim: t = \d+\.\d+ s, \d+ exchanges", f["sim_err"], re.M), f["sim_err"]
    # vamex-fsw: --vehicle-id, --sim, --rate, --mission, --autostart: it flew the hop east at 100 Hz
    assert s["exchanges"] == END_S * RATE_HZ and s["refused"] == 0
    assert x[-1, S.R + 2] < x[0, S.R + 2] - 1.0            # climbing towards the hop's 3 m
    # --gcs (the parameters came over it), --augmentation, --controller, --config
    p = f["params"]
    assert p["AUG_MODE"] == 1                                 # tva, over the file's "none"
    assert p["MPC_KV_X"] == pytest.approx(2.25) and p["MPC_KV_Y"] == pytest.approx(2.0)
    assert p["COM_DISARM_PRFLT"] == pytest.approx(42.0)
    # --stats: the own work and the receive counts at exit
    assert "vamex-fsw[7]: received: gcs0 rx" in f["fsw_err"]


def test_fsw_quiet_and_duration(tmp_path):
    """--duration: it exits by itself (0) after that long; --quiet: without it the start line
    and the status texts are on stderr, with it not. The start line names the navigation mode:
    the estimator, vehicles/autopilot.toml's default."""
    import time

    runs = {}
    for quiet in (False, True):
        t0 = time.monotonic()
        p = subprocess.run(console("vamex-fsw") + ["--vehicle-id", "5", "--sim", f"udpout:127.0.0.1:{free_udp_port()}",
                                                  "--gcs", "none", "--duration", "1.0"] + (["--quiet"] if quiet else []),
                           capture_output=True, text=True, timeout=120)
        runs[quiet] = (p, time.monotonic() - t0)
    for quiet, (p, took) in runs.items():
        assert p.returncode == 0 and took >= 1.0, p.stderr
    assert "vamex-fsw[5]: sim udpout" in runs[False][0].stderr
    assert "navigation estimator" in runs[False][0].stderr
    assert "vamex-fsw[5]" not in runs[True][0].stderr


# --- vamex-gcs against the PX4-like stand-in ----------------------------------------------------------
@pytest.fixture
def bus3():
    """The stand-in as vehicle 3, so that every command below needs --vehicle 3. A fresh one for
    each test: the tests arm, take off and fly it, and run in random order."""
    b = new_bus(3)
    with mock_vehicle_process(b.vehicle_url, vehicle=3, speed=10.0):
        yield b


def gcs3(bus, *args, timeout_s=5, **kw):
    return run_gcs("--connect", bus.gcs_url, "--vehicle", "3", "--timeout", timeout_s, *args, **kw)


def _sent_commands(tlog: Path) -> list:
    return [m for _, m in read_tlog(tlog) if m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 255]


def test_gcs_vehicle_timeout_tlog_quiet(bus3, tmp_path):
    tlog = tmp_path / "arm.tlog"
    r = gcs3(bus3, "--tlog", tlog, "arm")
    assert r.returncode == 0 and "vehicle 3 is armed" in r.stdout, r.output
    assert "[INFO] Armed by external command" in r.stderr          # the vehicle's STATUSTEXT
    assert any(m.command == 400 and m.target_system == 3 for m in _sent_commands(tlog))
    assert {m.get_srcSystem() for _, m in read_tlog(tlog)} >= {3, 255}
    for q in ("-q", "--quiet"):
        r = gcs3(bus3, "disarm", q)
        assert r.returncode == 0 and "Disarmed" not in r.stderr and "[INFO]" not in r.stderr, r.output
    r = run_gcs("--connect", bus3.gcs_url, "--vehicle", "1", "--timeout", "1", "mode")
    assert r.returncode == 4 and "no heartbeat from vehicle 1" in r.stderr and "within 1 s" in r.stderr


def test_gcs_min_alt(tmp_path):
    r = run_gcs("check", SHORT_HOP, "--min-alt", "3.5")                # the hop flies at 3 m
    assert r.returncode == 3 and "outside the vehicle's range 3.5..100 m" in r.stderr, r.output
    assert run_gcs("check", SHORT_HOP, "--min-alt", "0").returncode == 0
    for cmd in (["upload", SHORT_HOP], ["fly", SHORT_HOP]):         # checked before connecting
        r = run_gcs("--connect", f"udpout:127.0.0.1:{free_udp_port()}", "--timeout", "1", *cmd, "--min-alt", "3.5")
        assert r.returncode == 3 and "3.5..100 m" in r.stderr, (cmd, r.output)


def test_gcs_arm_disarm_force_and_start_first(bus3, tmp_path):
    assert gcs3(bus3, "upload", SHORT_HOP).returncode == 0
    assert gcs3(bus3, "--tlog", tmp_path / "arm.tlog", "arm", "--force").returncode == 0
    assert gcs3(bus3, "takeoff", "4").returncode == 0                 # in the air from the next tick
    r = gcs3(bus3, "disarm")                                          # in flight: refused ...
    assert r.returncode == 1 and "COMPONENT_ARM_DISARM" in r.stderr, r.output
    r = gcs3(bus3, "--tlog", tmp_path / "disarm.tlog", "disarm", "--force")   # ... unless forced
    assert r.returncode == 0 and "is disarmed" in r.stdout, r.output
    for name, arm in (("arm", 1.0), ("disarm", 0.0)):                 # param2 21196: forced
        sent = [m for m in _sent_commands(tmp_path / f"{name}.tlog") if m.command == 400]
        assert [(m.param1, m.param2) for m in sent] == [(arm, 21196.0)], name
    r = gcs3(bus3, "--tlog", tmp_path / "start.tlog", "start", "--first", "2")
    assert r.returncode == 0 and "MISSION_START: ACCEPTED" in r.stdout, r.output
    (start,) = [m for m in _sent_commands(tmp_path / "start.tlog") if m.command == 300]
    assert start.param1 == 2.0


def test_gcs_keygen_force(tmp_path):
    key = tmp_path / "gcs.key"
    assert run_gcs("keygen", key).returncode == 0
    first = key.read_bytes()
    r = run_gcs("keygen", key)
    assert r.returncode == 3 and key.read_bytes() == first, r.output
    assert run_gcs("keygen", key, "--force").returncode == 0 and key.read_bytes() != first


def test_gcs_plot_system_and_fly_no_progress(bus3, tmp_path):
    tlog = tmp_path / "fly.tlog"
    r = gcs3(bus3, "--tlog", tlog, "fly", SHORT_HOP, "--no-progress", timeout_s=10)
    assert r.returncode == 0 and "result       complete" in r.stdout, r.output
    assert "fly short_hop.plan" not in r.stderr                      # no tqdm bar
    r = run_gcs("plot", tlog, "--output", tmp_path / "3.png", "--system", "3")
    assert r.returncode == 0 and "  system: 3" in r.stdout and "position_samples: 0" not in r.stdout, r.output
    assert (tmp_path / "3.png").read_bytes()[:4] == b"\x89PNG" and not (tmp_path / "fly.png").exists()
    r = run_gcs("plot", tlog, "-o", tmp_path / "9.png", "--system", "9")
    assert "position_samples: 0" in r.stdout or r.returncode != 0, r.output
