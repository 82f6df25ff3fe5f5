"""Waiting for the peer: blocking at once against spinning first (issue 12).

Run: .venv/bin/python bench/wait_spin.py [--rounds R] [--n N]
Two Python processes play lockstep over the project's UDP links on loopback, as vamex-sim and
vamex-fsw do: each waits for the other's datagram (Link.recv_chunks), works for WORK_US (a busy
loop standing for its Python work per exchange), and answers with a 300-byte datagram (Link.send).
Their waits block at once (spin budget 0) or spin first with the budget S (Link.spin_s:
protocol/wakeup.py SpinWait: poll, sched_yield, back off after repeated misses). Each
configuration runs with no other load and with LOADED busy-loop processes beside them (on 2 cores,
one more process wants a core: the spinner must not starve the others). Configurations alternate
round by round; printed: the median exchange time, its ratio to blocking, and the CPU time of
each side per exchange (its work included).
"""
import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

WORK_US = (65, 118)            # the simulator's and the flight software's work per exchange (issue 12)
SPINS_US = (0, 100, 200, 400)  # 0: block at once
LOADED = 1                     # busy processes beside the pair in the loaded runs
PAYLOAD = 300

PEER = r"""
import sys, time
sys.path.insert(0, sys.argv[5])
from protocol.links import open_link
port, spin_us, work_us, n = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
link = open_link(f"udpin:127.0.0.1:{port}")
link.spin_s = spin_us * 1e-6
print("ready", flush=True)
c0 = None
for i in range(n):
    got = []
    while not got:
        got = link.recv_chunks(1.0)
    if i == n // 10:
        c0 = time.process_time()
    end = time.perf_counter() + work_us * 1e-6
    while time.perf_counter() < end:
        pass
    link.send(got[-1])
print((time.process_time() - c0) / (n - n // 10 - 1) * 1e6, link.spin_counts["backoffs"], flush=True)
"""

BUSY = "while True: pass"


def run(spin_us: float, n: int, loaded: int) -> dict:
    from protocol.links import open_link
    from sitl.processes import free_udp_port

    port = free_udp_port()
    busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(loaded)]
    peer = subprocess.Popen([sys.executable, "-c", PEER, str(port), str(spin_us), str(WORK_US[1]), str(n), str(ROOT)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert peer.stdout.readline().strip() == "ready"
        link = open_link(f"udpout:127.0.0.1:{port}")
        link.spin_s = spin_us * 1e-6
        payload = bytes(PAYLOAD)
        times = []
        c0 = None
        for i in range(n):
            if i == n // 10:
                c0 = time.process_time()
            t0 = time.perf_counter()
            end = t0 + WORK_US[0] * 1e-6
            while time.perf_counter() < end:
                pass
            link.send(payload)
            got = []
            while not got:
                got = link.recv_chunks(1.0)
            times.append(time.perf_counter() - t0)
        cpu = (time.process_time() - c0) / (n - n // 10) * 1e6
        peer_cpu, peer_backoffs = peer.stdout.readline().split()
        link.close()
    finally:
        peer.wait(30)
        for b in busy:
            b.kill()
            b.wait()
    return {"median_us": statistics.median(times[n // 10:]) * 1e6, "cpu_us": cpu, "peer_cpu_us": float(peer_cpu),
            "backoffs": link.spin_counts["backoffs"] + int(peer_backoffs)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--n", type=int, default=3000, help="exchanges per run")
    args = ap.parse_args()
    res = {(load, spin): [] for load in (0, LOADED) for spin in SPINS_US}
    for _ in range(args.rounds):
        for load in (0, LOADED):
            for spin in SPINS_US:
                res[(load, spin)].append(run(spin, args.n, load))
    print(f"UDP lockstep between two Python processes (project links), work {WORK_US[0]} + {WORK_US[1]} us per "
          f"exchange, {args.n} exchanges x {args.rounds} rounds (medians):")
    for load in (0, LOADED):
        block = statistics.median(r["median_us"] for r in res[(load, 0)])
        print(f" {'no other load' if not load else f'{load} busy process(es) beside them'}:")
        for spin in SPINS_US:
            rs = res[(load, spin)]
            med = statistics.median(r["median_us"] for r in rs)
            cpu = statistics.median(r["cpu_us"] for r in rs)
            pcpu = statistics.median(r["peer_cpu_us"] for r in rs)
            what = "block at once" if spin == 0 else f"spin {spin:g} us, then block"
            print(f"  {what:24s} exchange {med:6.1f} us  ratio to blocking {med / block:.3f}  CPU per exchange: "
                  f"{WORK_US[0]} us side {cpu:6.1f} us, {WORK_US[1]} us side {pcpu:6.1f} us; "
                  f"back-offs {sum(r['backoffs'] for r in rs)}")
    print(json.dumps({f"{k[0]}/{k[1]}": v for k, v in res.items()}))


if __name__ == "__main__":
    main()
