"""Wall time of the whole default table build (issue 3 target: <= 5 min with --jobs 2).

Runs the command recorded in precomputed/README.md (the shipped table's `command_line`), with
its output redirected to a temporary folder, as a subprocess under the wall clock, then prints
the total and each (nu, contact) group's own build time (model, condensation, sweeps and
checks; groups run two at a time with --jobs 2), and whether the new file's data equal the
shipped table's.

    python benchmarks/table_build_time.py [--jobs 2] [--out benchmarks/results/table_build_time.txt]

About 3 min on this 2-core machine when idle; other work on the machine lengthens it.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "precomputed" / "afmfit_default_table.h5"
AFMFIT = str(Path(sys.executable).with_name("afmfit"))
TARGET_S = 300.0


def shipped_command() -> list[str]:
    import h5py

    with h5py.File(SHIPPED, "r") as f:
        cmd = f.attrs["command_line"]
    cmd = cmd.decode() if isinstance(cmd, bytes) else str(cmd)
    return shlex.split(cmd)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="also write the report here")
    args = ap.parse_args(argv)
    import h5py

    cmd = shipped_command()
    i = cmd.index("--out")
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "table.h5"
        cmd[i + 1] = str(target)
        if "--jobs" in cmd:
            cmd[cmd.index("--jobs") + 1] = str(args.jobs)
        run = [AFMFIT, *cmd[1:]]
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.run(run, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            print(proc.stderr[-2000:], file=sys.stderr)
            return 1
        lines.append(f"default table build, --jobs {args.jobs}, {os.cpu_count()} cores, "
                     f"load average {load:.2f} at start")
        lines.append(f"command: {' '.join(run[1:])}")
        verdict = "met" if wall <= TARGET_S else "MISSED"
        lines.append(f"wall time {wall:.1f} s (target <= {TARGET_S:.0f} s: {verdict})")
        with h5py.File(target, "r") as new, h5py.File(SHIPPED, "r") as old:
            lines.append(f"{'group':24s} {'build s':>8s} {'max |diff| vs shipped':>22s}")
            for name, g in new["slices"].items():
                a = g["log_ratio"][()]
                diff = (float(np.abs(a - old["slices"][name]["log_ratio"][()]).max())
                        if name in old["slices"] else float("nan"))
                lines.append(f"{name:24s} {g.attrs['build_s']:8.1f} {diff:22.2g}")
            lines.append(f"measured accuracy attribute: {new.attrs['accuracy']:.2g}")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
