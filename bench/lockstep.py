"""Lockstep speed: the 180 s digital-8 between two processes over zenoh, physics at 1 kHz.

Run: .venv/bin/python bench/lockstep.py
vamex-sim (--speed 0) and vamex-fsw (--mission digital8 --autostart, no ground station) on a
private zenoh bus, at 250 Hz and 1 kHz exchange, with zenoh's default and its low-latency
transport (zenoh-ll), and over UDP at 250 Hz. Prints the lockstep wall time and real-time
factor, the per-exchange wait for the answer (median, p99: transport both ways plus the flight
software's step) beside raw round trips of the same payload size between two Python processes
over zenoh (express, both transports) and UDP measured in the same run, and each process's peak resident memory.
Last line: lockstep_realtime_factor_250hz=<number>.
"""
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sitl.processes import Bus, ProcessGroup, console, free_port  # noqa: E402

FLIGHT_S = 180.0
PAYLOAD = 150          # bytes: HIL_STATE_QUATERNION + ROPE_STATE frames


def peak_rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def lockstep_run(rate: float, out: Path, transport: str = "zenoh") -> dict:
    """transport: "zenoh" (default transport), "zenoh-ll" (zenoh's low-latency transport) or "udp"."""
    bus = Bus.new(1, lowlatency=transport == "zenoh-ll")
    if transport.startswith("zenoh"):
        sim_url, fsw_url = bus.sim, bus.fsw_sim
    else:
        port = free_port()
        sim_url, fsw_url = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    tag = f"{transport}_{int(rate)}"
    summary = out / f"sim_{tag}.json"
    with ProcessGroup(out / f"logs_{tag}") as procs:
        sim = procs.start("sim", console("vamex-sim") + [
            "--connect", sim_url, "--rate", str(rate), "--speed", "0", "--end-time", str(FLIGHT_S),
            "--summary-json", str(summary), "--progress", "0"])
        fsw = procs.start("fsw", console("vamex-fsw") + [
            "--sim", fsw_url, "--gcs", "none", "--rate", str(rate),
            "--mission", str(ROOT / "missions" / "digital8.plan"), "--autostart", "--quiet"])
        rss = {"sim": 0.0, "fsw": 0.0}
        deadline = time.monotonic() + 900
        while sim.poll() is None and time.monotonic() < deadline:
            rss["sim"] = max(rss["sim"], peak_rss_mb(sim.pid))
            rss["fsw"] = max(rss["fsw"], peak_rss_mb(fsw.pid))
            time.sleep(0.5)
        procs.stop_all()
    s = json.loads(summary.read_text())
    s["peak_rss_mb"] = rss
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
    if kind == "zenoh-ll":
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
    port = free_port()
    echo = subprocess.Popen([sys.executable, "-c", PING, kind, "echo", str(port), str(n)])
    time.sleep(0.5)
    try:
        out = subprocess.run([sys.executable, "-c", PING, kind, "ping", str(port), str(n)],
                             capture_output=True, text=True, timeout=120, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        echo.kill()
        echo.wait()


def main():
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        runs = {}
        for rate in (250.0, 1000.0):
            for transport in ("zenoh", "zenoh-ll"):
                runs[(transport, rate)] = lockstep_run(rate, out, transport)
        runs[("udp", 250.0)] = lockstep_run(250.0, out, "udp")
    raw = {kind: raw_round_trip(kind) for kind in ("zenoh", "zenoh-ll", "udp")}
    for (transport, rate), s in runs.items():
        wall = s["lockstep_wall_s"]
        print(f"{transport:8s} {rate:6.0f} Hz exchange: {s['exchanges']} exchanges, {wall:.1f} s wall for "
              f"{s['sim_time_s']:.0f} s simulated = {s['sim_time_s'] / wall:.1f}x real time "
              f"(target {'<= 10' if rate == 250 else '<= 30'} s over zenoh); resends {s['resends']}")
        print(f"        answer wait per exchange: median {s['answer_wait_us_median']:.0f} us, "
              f"p99 {s['answer_wait_us_p99']:.0f} us; mean exchange {wall / s['exchanges'] * 1e6:.0f} us; "
              f"peak RSS sim {s['peak_rss_mb']['sim']:.0f} MB, fsw {s['peak_rss_mb']['fsw']:.0f} MB")
    for kind, r in raw.items():
        print(f"raw {kind:8s} round trip ({PAYLOAD} B, two Python processes): median {r['median_us']:.0f} us, "
              f"p99 {r['p99_us']:.0f} us")
    for rate in (250.0, 1000.0):
        d, ll = runs[("zenoh", rate)]["lockstep_wall_s"], runs[("zenoh-ll", rate)]["lockstep_wall_s"]
        print(f"zenoh {rate:.0f} Hz: low-latency transport / default = {ll / d:.2f} (wall time ratio)")
    s = runs[("zenoh", 250.0)]                   # the default transport, as vamex-sitl flies it
    print(f"lockstep_realtime_factor_250hz={s['sim_time_s'] / s['lockstep_wall_s']:.1f}")


if __name__ == "__main__":
    main()
