"""What a worker process that dies costs a batch: ``fit_paths(FOLDER, jobs=N)`` on copies of
the spot3 JPK curve, with no death and with the worker that fits one file killed each time
(``os._exit`` in the forked worker, as the out-of-memory killer or a crash in a library would).
On this 2-core machine jobs=8 is oversubscribed; it shows what the recovery costs when
there are many workers to keep busy.

    OMP_NUM_THREADS=1 python benchmarks/worker_death.py [--sizes 50,200,800] [--jobs 2,8]
                      [--repeat 3] [--out benchmarks/results/worker_death.txt]

In one process per size (the table and imports loaded once), best of `--repeat`, the two runs
alternating. The file killed is the sixth. Its row is an error row; every other row must be the
one of the run without a death (checked). The ratio of the two walls is what the recovery
costs (:mod:`afmfit.workerpool`): the items the death took down are fitted again as
suspects, one per worker at a time, then alone if they fail again, each death a fresh pool.
Runs on any commit whose ``afmfit.batch`` fits through ``_work_group`` (the recovery of
391153f fitted every task left alone, one pool each; that of ba24de4 its suspects one at a
time, halving the one that failed; their runs: results/worker_death_391153f.txt and
results/worker_death_ba24de4.txt).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JPK = ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
KILLED = "s_0005.jpk-force"
#: the parent process and batch._work_group of this run (forked workers inherit them)
_RUN: dict = {}


def _dying(args):
    """batch._work_group, but a worker process exits on the killed file (module level: the
    pool sends it to its workers by name)."""
    if os.getpid() != _RUN["parent"] and any(str(x).endswith(KILLED) for x in args[0]):
        os._exit(3)
    return _RUN["work"](args)


def _one_size(n: int, repeat: int, jobs: int) -> str:
    """In this process: the walls of n files without and with the death, and the check."""
    from afmfit import batch

    tmp = Path(tempfile.mkdtemp(prefix="afmfit_death_"))
    try:
        for i in range(n):
            os.link(JPK, tmp / f"s_{i:04d}.jpk-force")
        work = batch._work_group
        _RUN.update(parent=os.getpid(), work=work)
        kw = dict(r=10e-6, t=0.0, jobs=jobs, progress=False)
        best = {"no death": float("inf"), "one death": float("inf")}
        rows = {}
        for _ in range(repeat):
            for name, fn in (("no death", work), ("one death", _dying)):
                batch._work_group = fn
                t0 = time.perf_counter()
                rows[name] = batch.fit_paths([str(tmp)], **kw)
                best[name] = min(best[name], time.perf_counter() - t0)
                batch._work_group = work
        killed = [r for r in rows["one death"] if r["file"].endswith(KILLED)]
        others = [(a, b) for a, b in zip(rows["no death"], rows["one death"], strict=True)
                  if not b["file"].endswith(KILLED)]
        same = all(a == b for a, b in others)
        died = len(killed) == 1 and "died" in (killed[0]["error"] or "")
        return (f"{n:6d} {jobs:5d} {best['no death']:9.2f} {best['one death']:10.2f} "
                f"{best['one death'] / best['no death']:7.2f}  "
                f"{'yes' if same else 'NO'}  {'yes' if died else 'NO'}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="50,200,800")
    ap.add_argument("--jobs", default="2,8", help="worker processes, a list")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one is not None:  # the child: one size
        print(_one_size(a.one, a.repeat, int(a.jobs)))
        return 0
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True, check=False).stdout.strip()
    lines = [f"# worker_death.py --sizes {a.sizes} --jobs {a.jobs} --repeat {a.repeat}, "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, commit {commit}, "
             f"load average {os.getloadavg()[0]:.2f} at start",
             "# spot3 JPK copies, fit_paths(jobs=N), best of the runs (s); the killed file "
             f"{KILLED}",
             " files  jobs  no death  one death   ratio  other rows same  killed file's row "
             "says died"]
    print("\n".join(lines), flush=True)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    for jobs in (int(j) for j in a.jobs.split(",")):
        for n in (int(s) for s in a.sizes.split(",")):
            p = subprocess.run([sys.executable, __file__, "--one", str(n), "--repeat",
                                str(a.repeat), "--jobs", str(jobs)], capture_output=True,
                               text=True, env=env, check=False)
            if p.returncode:
                raise SystemExit(f"size {n}, jobs {jobs} failed:\n{p.stderr[-2000:]}")
            lines.append(p.stdout.strip())
            print(lines[-1], flush=True)
    if a.out:
        a.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
