"""Force maps: curves/s and peak memory of ``afmfit fit MAP --jobs 2`` as the map grows.

    python benchmarks/force_map.py [--sizes 64,256,1024] [--jobs 2] [--r-only] [--out FILE]

The largest public JPK maps at hand have 4 curves (tests/data/fmt-jpk-fd_map2x2_extracted,
12 030 points a segment), so maps of N curves are built by repeating its curves (N/4 copies of
each, ~0.25 MB a curve on disk). Each map is fitted in a fresh process, ``--r 10e-6 --t 0
--quiet --out``, three times: streamed (today: ranges of curves read by the workers, one curve
at a time); streamed with glibc's own malloc thresholds (``GLIBC_TUNABLES`` set, so
:func:`afmfit.heap.keep_freed_memory` leaves them: the baseline of the freed memory the fit
command keeps, path "glibc"); and, as the baseline of streaming in the same run, the
whole-file path (the map loaded whole and its curves sent to the workers:
``batch.STREAM_MIN_CURVES`` set beyond N). Peak memory is the largest resident set of the
process and its workers (``RUSAGE_CHILDREN`` of a wrapper process). The rows of every path
are compared with the streamed ones (identical CSV files). Then the memory the JPK
reader's open archive holds (tracemalloc), through the compact zip index and through
zipfile (the reader's fall-back), per curve of each map.

``--r-only`` fits with ``--r 10e-6`` alone, a user's first run: E and t found together, and
where the data do not determine t (as for most of these curves) its upper bound from the
profile of t (results in ``force_map_r_only.txt``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "tests" / "data" / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
#: run afmfit's CLI in a child and print that child tree's peak RSS (KiB) last
WRAPPER = ("import resource, subprocess, sys; "
           "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL); "
           "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
#: the CLI with the whole-file path (the map loaded whole, curves sent to the workers)
WHOLE = ("import sys; import afmfit.batch as b; b.STREAM_MIN_CURVES = 10 ** 9; "
         "from afmfit.cli import main; sys.argv[0] = 'afmfit'; main()")
STREAMED = "import sys; from afmfit.cli import main; sys.argv[0] = 'afmfit'; main()"
#: (label, code, environment added) of each run of a map: streamed; streamed with glibc's own
#: malloc thresholds (GLIBC_TUNABLES set: afmfit.heap leaves them), the baseline of the memory
#: the fit command keeps for reuse; the whole-file path
PATHS = (("streamed", STREAMED, {}), ("glibc", STREAMED, {"GLIBC_TUNABLES": ""}),
         ("whole", WHOLE, {}))


def build_map(dst: Path, n: int) -> Path:
    """A map of `n` curves: curve k is curve k mod 4 of MAP."""
    from afmfit.curves.jpk_maps import repeat_map

    return repeat_map(MAP, dst, n)


def archive_kb(path: Path, zip_index: bool) -> float:
    """kB traced for the JPK reader's open archive of `path`: through the compact zip index,
    or (`zip_index` False) through zipfile, the reader's fall-back."""
    import gc
    import tracemalloc

    from afmfit.curves import jpk, zipindex

    def declined(_path):
        raise zipindex.ZipNotUnderstood("benchmark: zipfile asked for")

    real = jpk.ZipIndex
    if not zip_index:
        jpk.ZipIndex = declined
    gc.collect()
    tracemalloc.start()
    try:
        archive = jpk._JPKArchive(path)
        kb = tracemalloc.get_traced_memory()[0] / 1e3
        archive.close()
    finally:
        tracemalloc.stop()
        jpk.ZipIndex = real
    return kb


def run(code: str, path: Path, out: Path, jobs: int, r_only: bool = False,
        extra_env=None) -> tuple[float, float]:
    """(wall s, peak RSS MB) of one fit of `path` in a fresh process (`extra_env` added to
    its environment)."""
    cmd = [sys.executable, "-c", WRAPPER, sys.executable, "-c", code, "fit", str(path),
           "--r", "10e-6", *([] if r_only else ["--t", "0"]), "--jobs", str(jobs), "--quiet",
           "--out", str(out)]
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", **(extra_env or {}))
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    wall = time.perf_counter() - t0
    return wall, int(res.stdout.strip().splitlines()[-1]) / 1024


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="64,256,1024", help="curves per map")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--r-only", action="store_true",
                    help="fit with --r alone (E and t found), not --r and --t 0")
    ap.add_argument("--out", default=None, help="default benchmarks/results/force_map.txt "
                    "(force_map_r_only.txt with --r-only); '' writes nothing")
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = str(ROOT / "benchmarks" / "results" /
                       ("force_map_r_only.txt" if args.r_only else "force_map.txt"))
    lines: list[str] = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    load = os.getloadavg()[0]
    say(f"# force_map.py --sizes {args.sizes} --jobs {args.jobs}"
        + (" --r-only (afmfit fit MAP --r 10e-6)" if args.r_only else
           " (afmfit fit MAP --r 10e-6 --t 0)"))
    say(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, "
        f"load average {load:.2f} at start; maps built from {MAP.name}")
    say(f"{'curves':>7} {'MB file':>8} {'path':>9} {'wall s':>7} {'curves/s':>9} "
        f"{'peak MB':>8}  rows")
    with tempfile.TemporaryDirectory(prefix="afmfit_map_") as tmp:
        tmp = Path(tmp)
        for n in (int(s) for s in args.sizes.split(",")):
            path = build_map(tmp / f"map{n}.jpk-force-map", n)
            mb = path.stat().st_size / 1e6
            outs = {}
            for label, code, env in PATHS:
                outs[label] = tmp / f"{label}{n}.csv"
                wall, peak = run(code, path, outs[label], args.jobs, args.r_only, env)
                same = "" if label == "streamed" else (
                    "identical" if outs[label].read_bytes() == outs["streamed"].read_bytes()
                    else "DIFFER")
                say(f"{n:>7} {mb:>8.1f} {label:>9} {wall:>7.2f} {n / wall:>9.1f} "
                    f"{peak:>8.0f}  {same}")
        say("memory of the open archive (tracemalloc), what every process reading the map holds:")
        for n in (int(s) for s in args.sizes.split(",")):
            path = build_map(tmp / f"map{n}.jpk-force-map", n)
            index, zipf = archive_kb(path, True) / n, archive_kb(path, False) / n
            say(f"   {n:>5} curves: {index:.1f} kB a curve (zip index), {zipf:.1f} kB a curve "
                "(zipfile, the baseline)")
            path.unlink()
    say(f"# load average {os.getloadavg()[0]:.2f} at the end")
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
        print(f"(written to {args.out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
