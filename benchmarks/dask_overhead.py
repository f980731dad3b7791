"""``afmfit fit --dask local:2`` against ``--jobs 2`` (the baseline, same run): overhead and
client memory.

    python benchmarks/dask_overhead.py [--n 1000,10000] [--out benchmarks/results/dask_overhead.txt]

For each N: N simulated curves (one CSV file each; the sample_curves/pdms_sharp_tip.csv scene,
independent noise seeds, written by benchmarks/fit_speed.py's generator), fitted by one whole
``afmfit fit DIR --r 50e-9 --t T --quiet --out rows.csv`` process with ``--jobs 2`` and with
``--dask local:2`` (which starts its LocalCluster inside the process; that start-up is part of
its time). Printed: wall time, curves/s, the ratio dask/jobs (goal <= 1.1), the client
process's own peak resident memory (VmHWM of the afmfit process, not of its workers; goal: the
same at 10^3 and 10^4 curves), the CPU seconds of the client process itself (with --dask it
also runs the scheduler and the nannies) and of its worker processes (getrusage CHILDREN: the
workers are its children in both modes), and the number of tasks (--dask: chunks of files,
:data:`afmfit.distributed.MAX_CHUNK_FILES`). CPU seconds hold up on a loaded machine, wall
times do not: ``--repeat`` runs both modes alternately and keeps each one's best wall time.
Both runs write the same CSV (checked).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_speed import R, env1, make_sim  # noqa: E402

#: run the CLI and print its own peak RSS (kB) from /proc/self/status on exit
RUNNER = ("import atexit, resource, sys\n"
          "def hwm():\n"
          "    for line in open('/proc/self/status'):\n"
          "        if line.startswith('VmHWM'):\n"
          "            sys.stderr.write('VMHWM ' + line.split()[1] + '\\n')\n"
          "    ru = resource.getrusage(resource.RUSAGE_SELF)\n"
          "    sys.stderr.write(f'CPUS {ru.ru_utime + ru.ru_stime}\\n')\n"
          "    rc = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
          "    sys.stderr.write(f'KIDS {rc.ru_utime + rc.ru_stime}\\n')\n"
          "atexit.register(hwm)\n"
          "from afmfit.cli import main\n"
          "sys.argv = ['afmfit'] + sys.argv[1:]\n"
          "main()\n")


def run(args: list[str]) -> tuple[float, float, float, float]:
    """(wall s, client peak RSS MB, client CPU s, workers' CPU s) of one afmfit process."""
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

    return wall, last("VMHWM") / 1024, last("CPUS"), last("KIDS")


def n_chunks(n_files: int, workers: int = 2) -> int:
    """The number of tasks --dask local:`workers` makes of `n_files` files."""
    from afmfit.distributed import CHUNKS_PER_WORKER, MAX_CHUNK_FILES

    size = max(1, min(MAX_CHUNK_FILES, math.ceil(n_files / (CHUNKS_PER_WORKER * workers))))
    return math.ceil(n_files / size)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", default="1000,10000", help="curve counts, comma-separated")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs of each mode, alternately; the best wall time is kept")
    ap.add_argument("--out", default=None, help="also write the table to this file")
    a = ap.parse_args(argv)
    lines = [f"# {' '.join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}",
             f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, "
             f"load average {os.getloadavg()[0]:.2f} at start",
             f"{'curves':>7} {'mode':>14} {'wall (s)':>9} {'curves/s':>9} {'client MB':>10} "
             f"{'client CPU s':>13} {'workers CPU s':>14} {'tasks':>6} {'ratio':>6}"]
    print("\n".join(lines), flush=True)
    for n in (int(x) for x in a.n.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "curves"
            folder.mkdir()
            t = make_sim(folder, n)
            common = ["fit", str(folder), "--r", str(R), "--t", repr(t), "--quiet"]
            best = {}
            for _ in range(a.repeat):
                for mode, opt in (("--jobs 2", ["--jobs", "2"]),
                                  ("--dask local:2", ["--dask", "local:2"])):
                    out = f"{tmp}/{opt[0][2:]}.csv"
                    res = run([*common, *opt, "--out", out])
                    if mode not in best or res[0] < best[mode][0]:
                        best[mode] = res
            same = Path(f"{tmp}/jobs.csv").read_bytes() == Path(f"{tmp}/dask.csv").read_bytes()
            for mode, tasks in (("--jobs 2", ""), ("--dask local:2", n_chunks(n))):
                wall, mb, cpu, kids = best[mode]
                ratio = "" if mode == "--jobs 2" else f"{wall / best['--jobs 2'][0]:.2f}"
                line = (f"{n:>7} {mode:>14} {wall:>9.2f} {n / wall:>9.0f} {mb:>10.0f} "
                        f"{cpu:>13.1f} {kids:>14.1f} {tasks:>6} {ratio:>6}")
                print(line, flush=True)
                lines.append(line)
            note = f"#   rows identical: {same}; load average {os.getloadavg()[0]:.2f} after"
            print(note)
            lines.append(note)
    if a.out:
        Path(a.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
