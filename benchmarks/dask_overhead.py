"""``afmfit fit --dask local:2`` against ``--jobs 2`` (the baseline, same run): overhead and
client memory.

    python benchmarks/dask_overhead.py [--n 1000,10000] [--repeat 2]
                                       [--out benchmarks/results/dask_overhead.txt]

For each N: N simulated curves (one CSV file each; the sample_curves/pdms_sharp_tip.csv scene,
independent noise seeds, written by benchmarks/fit_speed.py's generator), fitted by one whole
``afmfit fit DIR --r 50e-9 --t T --quiet --out rows.csv`` process with ``--jobs 2`` and with
``--dask local:2``. The two run back to back, `--repeat` times, in alternating order (on a
shared machine the load drifts); every run is printed with the load average at its start.

The ratio (goal <= 1.1) is the whole command's, dask/jobs, of each mode's best wall time: the
LocalCluster that ``--dask local`` starts inside the process is part of what a user waits for.
"w/o start" takes that start-up (the wall time spent in :func:`afmfit.dask_client.dask_client`
before it hands the client on: scheduler, two worker processes importing dask, the BLAS
plugin) out of the dask time: about what a running cluster (``--dask tcp://...``) adds. The
start-up is fixed, so it weighs on 10^3 curves and hardly on 10^4. "pairs" is the median of
the ratios of the back-to-back pairs. With ``--together`` (default) both modes also run once
at the same time ("*" rows, wall times meaningless): "wCPU*" is the ratio of their workers' CPU
seconds, spent under the same load. Also printed: the client process's own peak resident
memory (VmHWM of the afmfit process, not of its workers; goal: the same at 10^3 and 10^4
curves), the CPU seconds of the client process itself (with --dask it also runs the
scheduler and the nannies) and of its worker processes (getrusage CHILDREN: the workers are its
children in both modes; "start CPU" is the part the dask workers spent before the client was
handed on), and the number of tasks (--dask: chunks of files,
:data:`afmfit.distributed.MAX_CHUNK_FILES`). CPU seconds hold up on a loaded machine better
than wall times. Both modes write the same CSV (checked).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import NamedTuple

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_speed import R, env1, make_sim  # noqa: E402

#: run the CLI and print its own peak RSS (kB) from /proc/self/status on exit, its CPU seconds
#: and its children's; with --dask also the cluster's start-up (wall s, workers' CPU s)
RUNNER = ("import atexit, resource, sys, time\n"
          "from contextlib import contextmanager\n"
          "def hwm():\n"
          "    for line in open('/proc/self/status'):\n"
          "        if line.startswith('VmHWM'):\n"
          "            sys.stderr.write('VMHWM ' + line.split()[1] + '\\n')\n"
          "    ru = resource.getrusage(resource.RUSAGE_SELF)\n"
          "    sys.stderr.write(f'CPUS {ru.ru_utime + ru.ru_stime}\\n')\n"
          "    rc = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
          "    sys.stderr.write(f'KIDS {rc.ru_utime + rc.ru_stime}\\n')\n"
          "atexit.register(hwm)\n"
          "import afmfit.dask_client as dc\n"
          "plain = dc.dask_client\n"
          "@contextmanager\n"
          "def timed(spec):\n"
          "    t0 = time.perf_counter()\n"
          "    with plain(spec) as client:\n"
          "        sys.stderr.write(f'STARTUP {time.perf_counter() - t0}\\n')\n"
          "        ru = client.run(resource.getrusage, resource.RUSAGE_SELF).values()\n"
          "        cpu = sum(r.ru_utime + r.ru_stime for r in ru)\n"
          "        sys.stderr.write(f'WSTART {cpu}\\n')\n"
          "        yield client\n"
          "dc.dask_client = timed\n"
          "from afmfit.cli import main\n"
          "sys.argv = ['afmfit'] + sys.argv[1:]\n"
          "main()\n")


class Run(NamedTuple):
    """One afmfit process: wall s, client peak RSS MB, client CPU s, workers' CPU s, cluster
    start-up wall s and workers' CPU s by then (nan without --dask), load average at start."""

    wall: float
    mb: float
    cpu: float
    kids: float
    startup: float
    kids_startup: float
    load: float


def run(args: list[str]) -> Run:
    """Run ``afmfit ARGS`` in a fresh process, measured."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", RUNNER, *args], capture_output=True, text=True,
                       env=env1(), check=False)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"afmfit {' '.join(args[:3])} ... failed ({p.returncode}):\n"
                         f"{p.stderr[-2000:]}")

    def last(tag):
        vals = [float(line.split()[1]) for line in p.stderr.splitlines()
                if line.startswith(tag + " ")]
        return vals[-1] if vals else float("nan")

    return Run(wall, last("VMHWM") / 1024, last("CPUS"), last("KIDS"), last("STARTUP"),
               last("WSTART"), load)


def together(commands: list[list[str]]) -> list[Run]:
    """Run the `commands` at the same time: their wall times mean nothing, but their CPU
    seconds were spent on the same machine state (a shared VM's vCPUs change speed over
    minutes: CPU seconds of runs taken one after the other differ by several per cent)."""
    res: list[Run | None] = [None] * len(commands)

    def go(i):
        res[i] = run(commands[i])

    threads = [threading.Thread(target=go, args=(i,)) for i in range(len(commands))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if any(r is None for r in res):
        raise SystemExit("a run of both modes together failed")
    return res


def n_chunks(n_files: int, workers: int = 2) -> int:
    """The number of tasks --dask local:`workers` makes of `n_files` files."""
    from afmfit.distributed import CHUNKS_PER_WORKER, MAX_CHUNK_FILES

    size = max(1, min(MAX_CHUNK_FILES, math.ceil(n_files / (CHUNKS_PER_WORKER * workers))))
    return math.ceil(n_files / size)


MODES = {"--jobs 2": ["--jobs", "2"], "--dask local:2": ["--dask", "local:2"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", default="1000,10000", help="curve counts, comma-separated")
    ap.add_argument("--repeat", type=int, default=2,
                    help="runs of each mode, back to back in alternating order")
    ap.add_argument("--together", action=argparse.BooleanOptionalAction, default=True,
                    help="also run both modes at the same time, once, for their CPU seconds")
    ap.add_argument("--out", default=None, help="also write the table to this file")
    a = ap.parse_args(argv)
    lines = []

    def out(line=""):
        print(line, flush=True)
        lines.append(line)

    out(f"# {' '.join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}")
    out(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.2f} at start")
    head = (f"{'curves':>7} {'mode':>16} {'wall (s)':>9} {'curves/s':>9} {'start (s)':>9} "
            f"{'client MB':>9} {'client CPU s':>12} {'workers CPU s':>13} {'start CPU':>9} "
            f"{'tasks':>5} {'load':>5}")
    summary = []
    for n in (int(x) for x in a.n.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "curves"
            folder.mkdir()
            t = make_sim(folder, n)
            common = ["fit", str(folder), "--r", str(R), "--t", repr(t), "--quiet"]
            runs: dict[str, list[Run]] = {m: [] for m in MODES}
            out()
            out(head)
            for i in range(a.repeat):
                for mode in (list(MODES) if i % 2 == 0 else list(MODES)[::-1]):
                    opt = MODES[mode]
                    r = run([*common, *opt, "--out", f"{tmp}/{opt[0][2:]}.csv"])
                    runs[mode].append(r)
                    tasks = n_chunks(n) if "dask" in mode else ""
                    start = "" if math.isnan(r.startup) else f"{r.startup:.2f}"
                    kstart = "" if math.isnan(r.kids_startup) else f"{r.kids_startup:.1f}"
                    out(f"{n:>7} {mode:>16} {r.wall:>9.2f} {n / r.wall:>9.0f} {start:>9} "
                        f"{r.mb:>9.0f} {r.cpu:>12.1f} {r.kids:>13.1f} {kstart:>9} {tasks:>5} "
                        f"{r.load:>5.2f}")
            same = Path(f"{tmp}/jobs.csv").read_bytes() == Path(f"{tmp}/dask.csv").read_bytes()
            both = {}
            if a.together:
                both = together([[*common, *MODES[m], "--out", f"{tmp}/t{i}.csv"]
                                 for i, m in enumerate(MODES)])
                for mode, r in zip(MODES, both, strict=True):
                    out(f"{n:>7} {mode + ' *':>16} {r.wall:>9.2f} {'':>9} {'':>9} {r.mb:>9.0f} "
                        f"{r.cpu:>12.1f} {r.kids:>13.1f} {'':>9} {'':>5} {r.load:>5.2f}")
            jobs, dask = runs["--jobs 2"], runs["--dask local:2"]
            bj, bd = min(jobs, key=lambda r: r.wall), min(dask, key=lambda r: r.wall)
            pairs = statistics.median(d.wall / j.wall for j, d in zip(jobs, dask, strict=True))
            summary.append(
                f"{n:>7} {bd.wall / bj.wall:>6.2f} {(bd.wall - bd.startup) / bj.wall:>9.2f} "
                f"{pairs:>6.2f} {bj.mb:>8.0f} {bd.mb:>8.0f} {min(r.kids for r in jobs):>8.1f} "
                f"{min(r.kids for r in dask):>8.1f} {min(r.cpu for r in jobs):>7.1f} "
                f"{min(r.cpu for r in dask):>7.1f} {str(same):>5}"
                + (f" {both[1].kids / both[0].kids:>8.3f}" if both else ""))
            out(f"#   load average {os.getloadavg()[0]:.2f} after")
    out()
    out("# dask/jobs: ratio of the best wall times (goal <= 1.1), without the cluster start-up, "
        "median of the pairs;")
    out("# client peak MB (best-wall run; goal: the same at 10^3 and 10^4), least CPU s of the "
        "workers and of the client")
    if a.together:
        out("# wCPU*: workers' CPU s dask/jobs, both modes run at the same time (rows marked *)")
    out(f"{'curves':>7} {'ratio':>6} {'w/o start':>9} {'pairs':>6} {'MB jobs':>8} {'MB dask':>8} "
        f"{'wCPU job':>8} {'wCPU dsk':>8} {'cCPU j':>7} {'cCPU d':>7} {'same':>5}"
        + (f" {'wCPU*':>8}" if a.together else ""))
    for line in summary:
        out(line)
    if a.out:
        Path(a.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
