"""What a wind scenario costs an in-process flight: the 180 s digital-8 (baseline, 1 kHz control,
on the truth) without a scenario, with the calm scenario and with each file of scenarios/.

Run: .venv/bin/python bench/scenario_flight.py [TRIALS]
Prints per case the median wall and CPU time of the whole flight (run() as the campaigns call
it, the scenario's wind sampled inside it: turbulence filter, gusts, slope wind, then the profile
evaluated at each body on every physics step), the CPU ratio to the flight without a scenario,
and the CPU time of sampling the scenario's rows alone. The files' winds change the flight
itself (a vehicle blown off its path takes other branches), so the machinery's own cost is the
pair "2 m/s east" below: the same steady wind as RunConfig.wind, as a uniform scenario and as a
log-profile scenario. On a shared machine the CPU time is the steadier figure. Last line:
scenario_overhead=<CPU of the 2 m/s log-profile scenario / the same wind as RunConfig.wind>.
"""
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from simulator.scenario import SCENARIO_DIR, Scenario, load_scenario  # noqa: E402
from simulator.wind import WindConfig  # noqa: E402
from simulator.wind_field import ScenarioWind  # noqa: E402
from sitl.closed_loop import RunConfig, run  # noqa: E402

N_PHYS = 180_001 * 1          # physics steps of the flight (1 kHz control: one per exchange)


def median_times(cfg: RunConfig, trials: int) -> tuple[float, float]:
    walls, cpus = [], []
    for _ in range(trials):
        t, c = time.perf_counter(), time.process_time()
        run(cfg)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus)


def median_sampling(sc, trials: int) -> float:
    ts = []
    for _ in range(trials):
        t = time.process_time()
        ScenarioWind(sc, 1e-3).rows(N_PHYS)
        ts.append(time.process_time() - t)
    return statistics.median(ts)


def main(trials: int = 5) -> None:
    run(RunConfig(t_end_s=1.0))                                     # compile / load the cache
    run(RunConfig(t_end_s=1.0, scenario=SCENARIO_DIR / "melas_gusty.toml"))
    print(f"digital-8, baseline, 1 kHz, {trials} trials (medians)")
    print(f"  {'case':<28} {'wall':>8} {'CPU':>8} {'CPU ratio':>9}  sampling the rows (CPU)")
    base_wall, base = median_times(RunConfig(), trials)
    print(f"  {'no scenario':<28} {base_wall:7.3f}s {base:7.3f}s {1.0:8.2f}x")
    for f in sorted(SCENARIO_DIR.glob("*.toml")):
        sc = load_scenario(f)
        wall, cpu = median_times(RunConfig(scenario=sc), trials)
        sampling = median_sampling(sc, trials)
        print(f"  {sc.name:<28} {wall:7.3f}s {cpu:7.3f}s {cpu / base:8.2f}x  {sampling * 1e3:6.1f} ms")
    east = {"direction_deg": 90.0, "speed_m_s": 2.0}
    pair = {"2 m/s east, RunConfig.wind": RunConfig(wind=WindConfig(steady_ned_m_s=(0.0, 2.0, 0.0))),
            "2 m/s east, uniform scenario": RunConfig(scenario=Scenario.from_dict({"steady": east})),
            "2 m/s east, log scenario": RunConfig(scenario=Scenario.from_dict(
                {"steady": {**east, "profile": "log"}}))}
    cpus = {}
    for name, cfg in pair.items():
        wall, cpus[name] = median_times(cfg, trials)
        print(f"  {name:<28} {wall:7.3f}s {cpus[name]:7.3f}s {cpus[name] / base:8.2f}x")
    ratio = cpus["2 m/s east, log scenario"] / cpus["2 m/s east, RunConfig.wind"]
    print(f"scenario_overhead={ratio:.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
