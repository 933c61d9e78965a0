"""``analyze campaign`` throughput: 100 full nonlinear closed-loop flights (doublet_w, NDI on the
ANT-X model, 100 plants drawn at 1 sigma, 2 m/s wind), on local processes and on a Dask
LocalCluster with as many worker processes; wall time and flights/s of each (the cluster's
start-up reported apart), and one warm flight in this process for reference. The executor
times include each worker's cold start (imports), as a user's campaign pays it.

``python bench/bench_campaign.py [FLIGHTS]``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from antx_offboard.analysis.campaign import campaign_cases, run_case, summarize
from antx_offboard.commands.analyze_campaign import execute
from antx_offboard.files import load_config, load_experiment, load_model
from antx_offboard.paths import default_model_path


def run(flights: int = 100, experiment: str = "doublet_w", workers: int | None = None) -> dict:
    from distributed import LocalCluster

    workers = workers or os.cpu_count() or 1
    cfg = load_config()
    model = load_model(default_model_path())
    cases = campaign_cases([experiment], samples=flights, wind_m_s=2.0, seed=0)
    exps = {experiment: load_experiment(experiment)}
    out: dict = {"flights": flights, "experiment": experiment, "workers": workers}
    run_case(cases[0], cfg, model, exps)            # warm-up: imports, experiment and filter caches
    t = time.perf_counter()
    run_case(cases[0], cfg, model, exps)
    out["one_flight_in_process_s"] = time.perf_counter() - t

    t = time.perf_counter()
    local = execute(cases, cfg, model, exps, workers=workers, progress=False)
    wall = time.perf_counter() - t
    out["local_wall_s"], out["local_flights_per_s"] = wall, flights / wall

    t = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        out["dask_cluster_start_s"] = time.perf_counter() - t
        t = time.perf_counter()
        dask = execute(cases, cfg, model, exps, scheduler=cluster.scheduler_address, progress=False)
        wall = time.perf_counter() - t
    out["dask_wall_s"], out["dask_flights_per_s"] = wall, flights / wall
    s = summarize(local)[experiment]
    out["same_summary"] = s == summarize(dask)[experiment]
    out["fraction_completed"] = s["fraction_completed"]
    out["loss_of_control"] = s["loss_of_control"]
    return out


if __name__ == "__main__":
    for k, v in run(int(sys.argv[1]) if len(sys.argv) > 1 else 100).items():
        print(f"{k:26s} {v:10.3f}" if isinstance(v, float) else f"{k:26s} {v!s:>10}")
