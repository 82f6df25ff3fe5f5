"""Lockstep speed: the 180 s digital-8 between two processes, physics at 1 kHz (issue 12).

Run: .venv/bin/python bench/lockstep.py
vamex-sim (--speed 0) and vamex-fsw (--mission digital8 --autostart, navigation truth, no ground
station, --stats) over UDP on loopback (the fastest local link, vamex-sitl's default) and over
zenoh (vamex-sitl's bus, on zenoh's low-latency transport; zenoh-std: the standard transport), at
250 Hz and 1 kHz exchange. Prints per run: the lockstep wall time and real-time factor; the work
per exchange measured inside each process, waiting excluded (simulator: compiled step, codecs,
shell, send, parse; flight software: parse, sensor frames, step, send) and their sum; the answer
wait; each process's peak resident memory; and the ratio of wall time per exchange to (that link's
raw round trip + the work), with raw round trips of the same payload between two Python processes
measured in the same run.
The last two lines: lockstep_realtime_factor_250hz_zenoh=<zenoh> and then
lockstep_realtime_factor_250hz=<fastest local link>.

--sensors on|off|both: vamex-sim's sensor messages (issue 11; default on, as vamex-sim runs);
both = every run twice. --doc FILE: also write the figures as a page (docs/lockstep_figures.md),
its verdicts computed from its numbers. Always printed first: the simulator's own Python work per exchange with
and without sensors, in one process without a link (Lockstep.step + state_messages + handle of
one answer), and the parts of it (compiled step, state codec, sensor codec). --quick: only the
UDP run at 250 Hz (and no raw round trips). --codec-ab PAIRS, --spin-ab PAIRS: A/B runs of UDP at
250 Hz, alternated pair by pair, with medians (--codec of both programs; --spin-us 0 against
--spin-us US of both programs, with each process's CPU time in the lockstep).
"""
import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocol.links import DEFAULT_SPIN_US  # noqa: E402
from protocol.zenoh_runtime import SINGLE_RUNTIME  # noqa: E402
from sitl.processes import Bus, ProcessGroup, console, free_port  # noqa: E402

FLIGHT_S = 180.0
PAYLOAD = 150          # bytes: HIL_STATE_QUATERNION + ROPE_STATE frames


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far (an exited one not yet reaped: its total)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _exited(pid: int) -> bool:
    """Whether the child exited, leaving it unreaped (its /proc entry keeps its CPU time)."""
    return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None


def peak_rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def in_process_cost(sensors: bool, n: int = 5000, compiled: bool = True) -> dict:
    """Per exchange [us], warm, no link: total, compiled step (plant + sensor sampling), state
    codec, sensor codec (frame_to_messages); the datagram made as vamex-sim makes it (compiled:
    Lockstep.state_datagram; else the codec's messages packed by hot_codec.pack_message)."""
    from protocol import codec
    from protocol import mavlink_vamex as mv
    from protocol.hot_codec import pack_message
    from simulator import plant
    from simulator.lockstep import Lockstep
    from simulator.params import load_vehicle
    from simulator.sensors.suite import SensorSuite

    vp = load_vehicle()
    p = plant.pack(vp)
    w = vp.propulsion.rpm_max * math.pi / 30.0
    fsw = mv.MAVLink(None, srcSystem=1, srcComponent=1)
    best = None
    for _ in range(3):                        # the best of three: the machine is shared
        ls = Lockstep(vp, p=p, sensors=SensorSuite(p) if sensors else None, log=False, compiled_codec=compiled)
        answers = [fsw.decode(bytearray(codec.encode_actuator_controls(
            k * 4000, [0.6 * w * w] * 6, armed=True, lockstep=True, omega_max=w).pack(fsw))) for k in range(n)]
        t0 = time.perf_counter()
        for k in range(n):
            if ls.state_datagram(k % 256, 1, 25) is None:
                b"".join(pack_message(m, k % 256, 1, 25) or m.pack(fsw) for m in ls.state_messages())
            ls.handle(answers[k])
            ls.step()
        wall = time.perf_counter() - t0
        r = {"total": wall, "compiled_step": ls.time_plant_s, "state_codec": ls.time_codec_s,
             "sensor_codec": ls.time_sensor_codec_s}
        r = {k: v * 1e6 / n for k, v in r.items()}
        r["sensor_messages_per_exchange"] = ls.sensor_messages / n
        if best is None or r["total"] < best["total"]:
            best = r
    return best


def lockstep_run(rate: float, out: Path, transport: str = "zenoh", sensors: str = "on",
                 codec: str = "compiled", spin_us: float | None = None) -> dict:
    """transport: "zenoh" (vamex-sitl's bus: zenoh's low-latency transport), "zenoh-std" (the
    standard transport) or "udp";
    codec: --codec of both programs (compiled step datagrams, or the codec's messages); spin_us:
    --spin-us of both programs (None: their default). Adds each process's CPU time from the
    start of the lockstep to the simulator's exit (cpu_s)."""
    bus = Bus.new(1, lowlatency=transport == "zenoh")
    if transport.startswith("zenoh"):
        sim_url, fsw_url = bus.sim, bus.fsw_sim
    else:
        port = free_port()
        sim_url, fsw_url = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    spin = [] if spin_us is None else ["--spin-us", f"{spin_us:g}"]
    tag = f"{transport}_{int(rate)}_{sensors}_{codec}{'_spin' + spin[1] if spin else ''}"
    summary = out / f"sim_{tag}.json"
    with ProcessGroup(out / f"logs_{tag}") as procs:
        sim = procs.start("sim", console("vamex-sim") + [
            "--connect", sim_url, "--rate", str(rate), "--speed", "0", "--end-time", str(FLIGHT_S),
            "--summary-json", str(summary), "--progress", "0", "--sensors", sensors, "--codec", codec] + spin)
        fsw = procs.start("fsw", console("vamex-fsw") + ["--navigation", "truth",
            "--sim", fsw_url, "--gcs", "none", "--rate", str(rate),
            "--mission", str(ROOT / "missions" / "digital8.plan"), "--autostart", "--quiet", "--stats",
            "--codec", codec] + spin)
        rss = {"sim": 0.0, "fsw": 0.0}
        cpu0 = None
        deadline = time.monotonic() + 900
        while not _exited(sim.pid) and time.monotonic() < deadline:
            if cpu0 is None and "lockstep running" in procs.log("sim"):
                cpu0 = {"sim": cpu_s(sim.pid), "fsw": cpu_s(fsw.pid)}
            rss["sim"] = max(rss["sim"], peak_rss_mb(sim.pid))
            rss["fsw"] = max(rss["fsw"], peak_rss_mb(fsw.pid))
            time.sleep(0.05)
        cpu1 = {"sim": cpu_s(sim.pid), "fsw": cpu_s(fsw.pid)}
        procs.stop_all()
        fsw_log = procs.log("fsw")
    s = json.loads(summary.read_text())
    s["peak_rss_mb"] = rss
    s["cpu_s"] = {k: cpu1[k] - cpu0[k] if cpu0 else math.nan for k in cpu1}
    m = re.search(r"work per exchange \([^)]*\) ([0-9.]+) us", fsw_log)
    s["fsw_work_us_per_exchange"] = float(m.group(1)) if m else math.nan
    # the part of the flight software's work the simulator waits for: decode to answer sent
    m = re.search(r"answer latency \(decode to sent\) ([0-9.]+) us", fsw_log)
    s["fsw_answer_us"] = float(m.group(1)) if m else math.nan
    m = re.search(r"spin before block [0-9.]+ us: (\d+) waits spun, (\d+) answered within it, (\d+) back-offs", fsw_log)
    s["fsw_spin"] = dict(zip(("spins", "hits", "backoffs"), map(int, m.groups()))) if m else None
    return s


PING = r"""
import sys, time, json, socket
kind, role, port, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
payload = bytes(%d)
if kind == "udp":
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if role == "echo":
        s.bind(("127.0.0.1", port))
        for _ in range(n):
            d, a = s.recvfrom(2048); s.sendto(d, a)
        sys.exit(0)
    send = lambda: s.sendto(payload, ("127.0.0.1", port))
    recv = lambda: s.recvfrom(2048)
else:
    import zenoh
    c = zenoh.Config()
    c.insert_json5("scouting/multicast/enabled", "false")
    if kind == "zenoh":                 # as vamex-sitl's bus (the programs' runtime: raw_round_trip)
        c.insert_json5("transport/unicast/lowlatency", "true")
        c.insert_json5("transport/unicast/qos/enabled", "false")
    ep = json.dumps([f"tcp/127.0.0.1:{port}"])
    c.insert_json5("listen/endpoints" if role == "echo" else "connect/endpoints", ep)
    z = zenoh.open(c)
    out_key, in_key = ("b", "a") if role == "echo" else ("a", "b")
    pub = z.declare_publisher(out_key, express=True)
    sub = z.declare_subscriber(in_key)
    if role == "echo":
        for _ in range(n):
            pub.put(sub.recv().payload.to_bytes())
        time.sleep(0.5); z.close(); sys.exit(0)
    time.sleep(1.0)
    send = lambda: pub.put(payload)
    recv = lambda: sub.recv()
rtt = []
for _ in range(n):
    t = time.perf_counter(); send(); recv(); rtt.append(time.perf_counter() - t)
r = sorted(rtt[n // 10:])
print(json.dumps({"median_us": r[len(r) // 2] * 1e6, "p99_us": r[int(len(r) * 0.99)] * 1e6}))
""" % PAYLOAD


def raw_round_trip(kind: str, n: int = 3000) -> dict:
    """Median and p99 round trip of PAYLOAD bytes between two Python processes: UDP, or zenoh
    with the programs' runtime (protocol/zenoh_runtime.py) and a FIFO receive, as their links."""
    port = free_port()
    env = {**os.environ, "ZENOH_RUNTIME": os.environ.get("ZENOH_RUNTIME", SINGLE_RUNTIME)}
    echo = subprocess.Popen([sys.executable, "-c", PING, kind, "echo", str(port), str(n)], env=env)
    time.sleep(0.5)
    try:
        out = subprocess.run([sys.executable, "-c", PING, kind, "ping", str(port), str(n)],
                             capture_output=True, text=True, timeout=120, check=True, env=env)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        echo.kill()
        echo.wait()


def _verdict(ok: bool) -> str:
    return "met" if ok else "missed"


def figures_page(runs: dict, raw: dict, targets: dict) -> str:
    """The figures of one run as markdown; every verdict is computed here from the numbers."""
    lines = ["# Lockstep speed (bench/lockstep.py)", "",
             f"Written by `.venv/bin/python bench/lockstep.py --doc docs/lockstep_figures.md` on "
             f"{time.strftime('%Y-%m-%d %H:%M')}: the 180 s digital-8, navigation truth, between vamex-sim "
             "and vamex-fsw as separate processes. Work per exchange is measured inside both processes, "
             "waiting excluded. docs/processes.md, \"The lockstep hot path\", says where it goes.", "",
             "| link, rate, sensors | wall | real time | wall target | work per exchange: simulator + flight "
             "software | work target | flight software's answer latency | wall per exchange / (raw round trip + "
             "work) | peak RSS sim / fsw |",
             "|---|---|---|---|---|---|---|---|---|"]
    ratios, rss = [], []
    for (transport, rate, mode), s in runs.items():
        wall, n = s["lockstep_wall_s"], s["exchanges"]
        sim_w, fsw_w = s["work_us_per_exchange"], s["fsw_work_us_per_exchange"]
        work = sim_w + fsw_w
        target = targets.get((transport, rate))
        wall_t = "-" if target is None else f"<= {target:g} s: {_verdict(wall <= target)}"
        work_t = f"<= 60 us: {_verdict(work <= 60.0)}" if rate == 250.0 else "-"
        ratio = "-"
        if transport in raw:
            r = wall / n * 1e6 / (raw[transport]["median_us"] + work)
            ratios.append(r)
            ratio = f"{r:.2f}"
        mem = s["peak_rss_mb"]
        rss += [mem["sim"], mem["fsw"]]
        lines.append(f"| {transport} {rate:.0f} Hz, {mode} | {wall:.1f} s | {s['sim_time_s'] / wall:.1f}x | {wall_t} | "
                     f"{sim_w:.0f} + {fsw_w:.0f} = {work:.0f} us | {work_t} | {s['fsw_answer_us']:.0f} us | {ratio} | "
                     f"{mem['sim']:.0f} / {mem['fsw']:.0f} MB |")
    lines.append("")
    if raw:
        lines.append("Raw round trips of 150 bytes between two Python processes, same run: " + ", ".join(
            f"{k} {v['median_us']:.0f} us" for k, v in raw.items()) + ".")
        lines.append("")
    if ratios:
        lines.append(f"Largest ratio {max(ratios):.2f} against the target of at most 1.5: "
                     f"{_verdict(max(ratios) <= 1.5)}.")
    lines.append(f"Largest peak resident memory {max(rss):.0f} MB against the target of under 250 MB: "
                 f"{_verdict(max(rss) < 250.0)}.")
    return "\n".join(lines) + "\n"


def _median(v: list) -> float:
    return statistics.median(v)


def ab(pairs: int, what: str, configs: dict) -> dict:
    """UDP, 250 Hz: lockstep_run with each of configs' keyword sets, alternated pair by pair;
    prints each run and the medians, returns {label: {figure: median}}."""
    figures = {c: {"wall": [], "sim_work": [], "fsw_work": [], "sim_cpu": [], "fsw_cpu": []} for c in configs}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(pairs):
            for c, kw in configs.items():
                s = lockstep_run(250.0, Path(tmp) / f"{i}", "udp", "on", **kw)
                n = s["exchanges"]
                f = figures[c]
                f["wall"].append(s["lockstep_wall_s"])
                f["sim_work"].append(s["work_us_per_exchange"])
                f["fsw_work"].append(s["fsw_work_us_per_exchange"])
                f["sim_cpu"].append(s["cpu_s"]["sim"] * 1e6 / n)
                f["fsw_cpu"].append(s["cpu_s"]["fsw"] * 1e6 / n)
                spins = "; ".join(f"{who} spun {sp['spins']} waits, {sp['hits']} answered, {sp['backoffs']} back-offs"
                                  for who, sp in (("simulator", s["spin"]), ("flight software", s["fsw_spin"])) if sp)
                print(f"  pair {i + 1}, {what} {c:8s}: {s['lockstep_wall_s']:.1f} s wall ({s['lockstep_wall_s'] / n * 1e6:.0f} "
                      f"us/exchange), work per exchange: simulator {s['work_us_per_exchange']:.0f} us, flight software "
                      f"{s['fsw_work_us_per_exchange']:.0f} us; CPU per exchange: simulator {f['sim_cpu'][-1]:.0f} us, "
                      f"flight software {f['fsw_cpu'][-1]:.0f} us; {spins}; resends {s['resends']}", flush=True)
    med = {c: {k: _median(v) for k, v in f.items()} for c, f in figures.items()}
    print(f"{what} A/B (UDP 250 Hz, the {FLIGHT_S:g} s flight, {pairs} pairs, medians):")
    for c, m in med.items():
        print(f"  {what} {c:8s}: wall {m['wall']:.2f} s; work per exchange simulator {m['sim_work']:.0f} us, flight "
              f"software {m['fsw_work']:.0f} us; CPU per exchange simulator {m['sim_cpu']:.0f} us, flight software "
              f"{m['fsw_cpu']:.0f} us")
    return med


def codec_ab(pairs: int) -> None:
    """--codec python against compiled (both programs)."""
    med = ab(pairs, "--codec", {"python": {"codec": "python"}, "compiled": {"codec": "compiled"}})
    print(f"codec wall ratio python / compiled {med['python']['wall'] / med['compiled']['wall']:.2f}")


def spin_ab(pairs: int, spin_us: float) -> None:
    """--spin-us 0 (block at once) against --spin-us spin_us (both programs)."""
    on = f"{spin_us:g}"
    med = ab(pairs, "--spin-us", {"0": {"spin_us": 0.0}, on: {"spin_us": spin_us}})
    print(f"spin wall ratio {on} / 0: {med[on]['wall'] / med['0']['wall']:.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensors", choices=("on", "off", "both"), default="on")
    ap.add_argument("--quick", action="store_true", help="only UDP at 250 Hz, no raw round trips")
    ap.add_argument("--doc", type=Path, default=None, help="write the figures as a markdown page")
    ap.add_argument("--codec-ab", type=int, default=0, metavar="PAIRS",
                    help="only UDP at 250 Hz: PAIRS runs of --codec python and compiled (both programs), alternated")
    ap.add_argument("--spin-ab", type=int, default=0, metavar="PAIRS",
                    help="only UDP at 250 Hz: PAIRS runs of --spin-us 0 and --spin-us US (both programs), alternated")
    ap.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_US, metavar="US",
                    help=f"the spin budget of --spin-ab's second configuration (default {DEFAULT_SPIN_US:g})")
    args = ap.parse_args()
    for on in (False, True):
        for compiled in (False, True):
            c = in_process_cost(on, compiled=compiled)
            print(f"in-process, sensors {'on ' if on else 'off'}, {'compiled' if compiled else 'codec   '} datagram: "
                  f"{c['total']:.1f} us/exchange (compiled step {c['compiled_step']:.1f}, state codec "
                  f"{c['state_codec']:.1f}, sensor codec {c['sensor_codec']:.1f}; "
                  f"{c['sensor_messages_per_exchange']:.2f} sensor messages/exchange)")
    if args.codec_ab:
        codec_ab(args.codec_ab)
        return
    if args.spin_ab:
        spin_ab(args.spin_ab, args.spin_us)
        return
    modes = ("off", "on") if args.sensors == "both" else (args.sensors,)
    combos = [("udp", 250.0)] if args.quick else \
        [("udp", 250.0), ("udp", 1000.0), ("zenoh", 250.0), ("zenoh-std", 250.0), ("zenoh", 1000.0)]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        runs = {}
        for transport, rate in combos:
            for mode in modes:
                runs[(transport, rate, mode)] = lockstep_run(rate, out, transport, mode)
    raw = {} if args.quick else {kind: raw_round_trip(kind) for kind in ("zenoh", "zenoh-std", "udp")}
    targets = {("udp", 250.0): 6.0, ("udp", 1000.0): 20.0, ("zenoh", 250.0): 15.0}
    for (transport, rate, mode), s in runs.items():
        wall = s["lockstep_wall_s"]
        n = s["exchanges"]
        split = s["time_split_s"]
        sim_work, fsw_work = s["work_us_per_exchange"], s["fsw_work_us_per_exchange"]
        work = sim_work + fsw_work
        per_exchange = wall / n * 1e6
        target = targets.get((transport, rate))
        verdict = "" if target is None else f" (target <= {target:g} s: {'met' if wall <= target else 'missed'})"
        print(f"{transport:8s} {rate:6.0f} Hz, sensors {mode}: {n} exchanges, {wall:.1f} s wall for "
              f"{s['sim_time_s']:.0f} s simulated = {s['sim_time_s'] / wall:.1f}x real time{verdict}; resends {s['resends']}")
        print(f"        work per exchange: simulator {sim_work:.0f} us (compiled step {split['plant'] * 1e6 / n:.0f}, "
              f"codec {split['codec'] * 1e6 / n:.0f}, sensor codec {split['sensor_codec'] * 1e6 / n:.0f}, send "
              f"{split['link_send'] * 1e6 / n:.0f}, parse {split['link_parse'] * 1e6 / n:.0f}) + flight software "
              f"{fsw_work:.0f} us = {work:.0f} us{' (target <= 60 us)' if rate == 250.0 else ''}; the flight "
              f"software's answer latency (decode to sent) {s['fsw_answer_us']:.0f} us")
        line = (f"        mean exchange {per_exchange:.0f} us; answer wait median {s['answer_wait_us_median']:.0f} us, "
                f"p99 {s['answer_wait_us_p99']:.0f} us; CPU per exchange sim {s['cpu_s']['sim'] * 1e6 / n:.0f} us, "
                f"fsw {s['cpu_s']['fsw'] * 1e6 / n:.0f} us; peak RSS sim {s['peak_rss_mb']['sim']:.0f} MB, "
                f"fsw {s['peak_rss_mb']['fsw']:.0f} MB")
        if transport in raw:
            rtt = raw[transport]["median_us"]
            line += (f"; wall / (raw round trip {rtt:.0f} us + work) = {per_exchange / (rtt + work):.2f} "
                     f"(target <= 1.5)")
        print(line)
    for kind, r in raw.items():
        print(f"raw {kind:8s} round trip ({PAYLOAD} B, two Python processes): median {r['median_us']:.0f} us, "
              f"p99 {r['p99_us']:.0f} us")
    if args.doc is not None:
        args.doc.write_text(figures_page(runs, raw, targets))
        print(f"wrote {args.doc}")
    m = modes[-1]
    if not args.quick:
        s = runs[("zenoh", 250.0, m)]
        print(f"lockstep_realtime_factor_250hz_zenoh={s['sim_time_s'] / s['lockstep_wall_s']:.1f}")
    s = runs[("udp", 250.0, m)]                  # the fastest local link, vamex-sitl's default
    print(f"lockstep_realtime_factor_250hz={s['sim_time_s'] / s['lockstep_wall_s']:.1f}")


if __name__ == "__main__":
    main()
