"""Fit a study on a SLURM cluster through dask-jobqueue (an example: adapt it; not run in CI).

    pip install 'afmfit[dask]' dask-jobqueue
    python docs/examples/slurm_fit.py /shared/study/maps --r 10e-6 --out /shared/study/results.csv

The paths must be on a file system every node sees. For PBS use ``PBSCluster`` with the same
arguments (``queue``, ``account``, ``cores``, ``memory``, ``walltime``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import afmfit


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--r", type=float, required=True, help="tip radius (m)")
    ap.add_argument("--t", type=float, default=None, help="surface tension (N/m)")
    ap.add_argument("--out", required=True, help="results CSV (journal beside it)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--jobs", type=int, default=8, help="SLURM jobs (one worker each)")
    a = ap.parse_args()

    from dask_jobqueue import SLURMCluster
    from distributed import Client

    from afmfit.dask_client import prepare_client

    # Dask settings: the YAML of docs/dask.md ("Settings for your own cluster") in
    # ~/.config/dask/ of a home every node shares is read by this process (the scheduler)
    # and by every worker. One single-threaded worker process per job: afmfit's fits are serial
    cluster = SLURMCluster(queue="normal", account="my-lab", cores=1, processes=1,
                           memory="4GB", walltime="02:00:00")
    cluster.scale(jobs=a.jobs)
    with Client(cluster) as client:
        prepare_client(client)  # one BLAS thread per worker
        res = afmfit.fit(a.paths, r=a.r, t=a.t, client=client, journal=a.out + ".journal",
                         resume=a.resume, progress=True)
        res.to_csv(a.out)
    Path(a.out + ".journal").unlink(missing_ok=True)  # complete: the journal is done
    print(f"{len(res)} curves, {len(res.failed)} failed -> {a.out}")


if __name__ == "__main__":
    main()
