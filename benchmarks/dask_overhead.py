"""``afmfit fit --dask local:2`` against ``--jobs 2`` (the baseline, same run): overhead and
client memory.

    python benchmarks/dask_overhead.py [--n 1000,10000] [--out benchmarks/results/dask_overhead.txt]

For each N: N simulated curves (one CSV file each; the sample_curves/pdms_sharp_tip.csv scene,
independent noise seeds, written by benchmarks/fit_speed.py's generator), fitted by one whole
``afmfit fit DIR --r 50e-9 --t T --quiet --out rows.csv`` process with ``--jobs 2`` and with
``--dask local:2`` (which starts its LocalCluster inside the process; that start-up is part of
its time). Printed: wall time, curves/s, the ratio dask/jobs (goal <= 1.1) and the client
process's own peak resident memory (VmHWM of the afmfit process, not of its workers; goal: the
same at 10^3 and 10^4 curves). Both runs write the same CSV (checked).
"""

from __future__ import annotations

import argparse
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
          "atexit.register(hwm)\n"
          "from afmfit.cli import main\n"
          "sys.argv = ['afmfit'] + sys.argv[1:]\n"
          "main()\n")


def run(args: list[str]) -> tuple[float, float, float]:
    """(wall s, client peak RSS MB, client CPU s) of one afmfit process."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", RUNNER, *args], capture_output=True, text=True,
                       env=env1(), check=False)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"afmfit {' '.join(args[:3])} ... failed ({p.returncode}):\n"
                         f"{p.stderr[-2000:]}")
    kb = [int(line.split()[1]) for line in p.stderr.splitlines() if line.startswith("VMHWM")]
    cpu = [float(line.split()[1]) for line in p.stderr.splitlines() if line.startswith("CPUS")]
    return wall, (kb[-1] / 1024 if kb else float("nan")), (cpu[-1] if cpu else float("nan"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", default="1000,10000", help="curve counts, comma-separated")
    ap.add_argument("--out", default=None, help="also write the table to this file")
    a = ap.parse_args(argv)
    lines = [f"# {' '.join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}",
             f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, "
             f"load average {os.getloadavg()[0]:.2f} at start",
             f"{'curves':>7} {'mode':>14} {'wall (s)':>9} {'curves/s':>9} {'client MB':>10} "
             f"{'client CPU s':>13} {'ratio':>6}"]
    print("\n".join(lines), flush=True)
    for n in (int(x) for x in a.n.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "curves"
            folder.mkdir()
            t = make_sim(folder, n)
            common = ["fit", str(folder), "--r", str(R), "--t", repr(t), "--quiet"]
            base, base_mb, base_cpu = run([*common, "--jobs", "2", "--out", f"{tmp}/jobs.csv"])
            dask, dask_mb, dask_cpu = run([*common, "--dask", "local:2", "--out",
                                           f"{tmp}/dask.csv"])
            same = Path(f"{tmp}/jobs.csv").read_bytes() == Path(f"{tmp}/dask.csv").read_bytes()
            for mode, wall, mb, cpu, ratio in (("--jobs 2", base, base_mb, base_cpu, ""),
                                               ("--dask local:2", dask, dask_mb, dask_cpu,
                                                f"{dask / base:.2f}")):
                line = (f"{n:>7} {mode:>14} {wall:>9.2f} {n / wall:>9.0f} {mb:>10.0f} "
                        f"{cpu:>13.1f} {ratio:>6}")
                print(line, flush=True)
                lines.append(line)
            note = f"#   rows identical: {same}"
            print(note)
            lines.append(note)
    if a.out:
        Path(a.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
