"""vamex-campaign replay --processes: a stored flight flown again by vamex-sim and vamex-fsw as
separate processes with the row's dispersed vehicle and wind (checked in vamex-sim's truth log);
an input that cannot reach the processes is refused by name."""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from campaign.engine import make_row, run_meta
from campaign.flight import fly
from campaign.spec import load_campaign
from campaign.store import Store

ROOT = Path(__file__).resolve().parent.parent

HOP = """
[campaign]
name = "hop"
mission = "{mission}"
configurations = ["pca"]
samples = 1
seed = 2
t_end_s = 25.0

[dispersion]
"vehicle.initial.balloon_position_m.0" = {{ dist = "uniform", low = 0.5, high = 1.0 }}
"wind.speed_m_s" = {{ dist = "uniform", low = 0.5, high = 1.0 }}
"wind.toward_deg" = {{ dist = "uniform", low = 0.0, high = 360.0 }}
{extra}
"""


def results(tmp_path, extra=""):
    """A one-flight results file, flown in-process without a cluster."""
    c = tmp_path / "hop.toml"
    c.write_text(HOP.format(mission=ROOT / "missions" / "short_hop.plan", extra=extra))
    spec = load_campaign(c)
    run_, flights = run_meta(spec), spec.flights()
    types = Store.input_types(flights)
    out = tmp_path / "hop.parquet"
    store = Store(out, run_["digest"], len(flights), types)
    store.open(resume=False)
    store.write_part([make_row(run_, f, fly(run_, f), types) for f in flights])
    store.consolidate()
    return out, flights[0]


def test_replay_as_processes_gets_the_dispersed_vehicle_and_wind(tmp_path):
    out, flight = results(tmp_path)
    logs = tmp_path / "procs"
    r = subprocess.run([sys.executable, "-m", "campaign.cli", "replay", flight["id"], "--results", str(out),
                        "--processes", "--out", str(logs)], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "flown again as vamex-sim + vamex-fsw processes" in r.stdout and "min_gamma_deg" in r.stdout
    truth = np.load(logs / "pca" / "truth.npz")
    speed, toward = flight["inputs"]["wind.speed_m_s"], math.radians(flight["inputs"]["wind.toward_deg"])
    assert np.allclose(truth["wind"][0, 0], [speed * math.cos(toward), speed * math.sin(toward), 0.0], atol=1e-9)
    assert truth["x"][0, 19] == flight["inputs"]["vehicle.initial.balloon_position_m.0"]   # the balloon's start, north


def test_replay_as_processes_refuses_an_input_that_cannot_reach_them(tmp_path):
    out, flight = results(tmp_path, '"wind.sigma_u_m_s" = { dist = "uniform", low = 0.2, high = 0.4 }')
    r = subprocess.run([sys.executable, "-m", "campaign.cli", "replay", flight["id"], "--results", str(out),
                        "--processes"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "wind.sigma_u_m_s" in r.stderr and "vamex-sim" in r.stderr, r.stderr
