"""Reading JPK files: the fast reader (afmfit.curves.jpk) against afmformats (issue 11).

    PYTHONPATH=. python benchmarks/jpk_read_speed.py [--copies 100] [--repeat 5]
                                                     [--out benchmarks/results/jpk_read_speed.txt]

One process, wall clock, median of `--repeat` runs (the table also gives the fastest run).

1. Per JPK test file (tests/data/*.jpk-*, afmformats 0.18.7's public JPK test files among
   them): milliseconds per curve for ``jpk.read_jpk(path)`` (all
   curves, every column decoded) and for ``afmformats.load_data(path)`` with every column
   decoded (afmformats decodes lazily, so the columns are asked for, as afmfit does).
2. `--copies` copies of tests/data/fmt-jpk-fd_spot3-0192.jpk-force in a temporary folder, read
   one after the other, the same two ways; then afmfit's loading step
   (``afmfit.curves.io.load_curves``, which routes JPK files through the fast reader) against
   the same with the reader declining everything (afmformats alone, the fall-back).
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import afmformats  # noqa: E402

from afmfit.curves import io as curves_io  # noqa: E402
from afmfit.curves import jpk  # noqa: E402

DATA = ROOT / "tests" / "data"
SPOT = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"


def files() -> list[Path]:
    """Every JPK file in tests/data (afmformats 0.18.7's public test files among them)."""
    return sorted(DATA.glob("*.jpk-*"))


def read_fast(paths: list[Path]) -> int:
    n = 0
    for p in paths:
        curves = jpk.read_jpk(p)
        if curves is None:
            raise RuntimeError(f"{p}: declined")
        n += len(curves)
    return n


def read_afmformats(paths: list[Path]) -> int:
    n = 0
    for p in paths:
        for d in afmformats.load_data(p):
            for column in d.columns:
                d[column]
            n += 1
    return n


def load_now(paths: list[Path]) -> int:
    """afmfit's loading step: load_curves, which routes JPK files through the fast reader."""
    return sum(len(curves_io.load_curves(p)) for p in paths)


def load_fallback(paths: list[Path]) -> int:
    """load_curves with the fast reader declining everything: afmformats alone."""
    real = jpk.jpk_datasets
    jpk.jpk_datasets = lambda path: None
    try:
        return load_now(paths)
    finally:
        jpk.jpk_datasets = real


def timed(fns: list, paths: list[Path], repeat: int) -> list[tuple[int, float, float]]:
    """(curves, median s, fastest s) of `repeat` runs of each fn(paths), runs interleaved
    (fn1, fn2, ..., fn1, fn2, ...) so that the machine's load drifts alike for all of them."""
    runs: list[list[float]] = [[] for _ in fns]
    counts = [0] * len(fns)
    for _ in range(repeat):
        for j, fn in enumerate(fns):
            t0 = time.perf_counter()
            counts[j] = fn(paths)
            runs[j].append(time.perf_counter() - t0)
    return [(n, statistics.median(r), min(r)) for n, r in zip(counts, runs, strict=True)]


def ratio(results: dict, slow: str, fast: str) -> str:
    (a, a_min), (b, b_min) = results[slow], results[fast]
    return f"{a / b:.1f}x ({a_min / b_min:.1f}x)"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    logging.getLogger("afmformats").setLevel(logging.CRITICAL + 1)

    lines = [
        "JPK reading: afmfit.curves.jpk.read_jpk vs afmformats.load_data (all columns decoded)",
        f"one process, median of {args.repeat} runs (fastest in brackets), ms per curve",
        f"afmformats {afmformats.__version__}, python {sys.version.split()[0]}, "
        f"{os.cpu_count()} CPUs, load average at start {os.getloadavg()[0]:.1f}",
        "",
        f"{'file':58s} {'curves':>6s} {'fast ms/curve':>18s} {'afmformats ms/curve':>22s}"
        f" {'speed-up (fastest)':>19s}",
    ]
    for p in files():
        name = ("data/" if p.parent == DATA else "sdist/") + p.name
        if jpk.read_jpk(p) is None:
            why = ""
            try:
                jpk.read_jpk_strict(p)
            except jpk.JPKNotUnderstood as exc:
                why = str(exc)
            lines.append(f"{name:58s} {'-':>6s} {'declined: ' + why}")
            continue
        (n, fast, fast_min), (_, ref, ref_min) = timed([read_fast, read_afmformats], [p],
                                                       args.repeat)
        lines.append(
            f"{name:58s} {n:6d} {1e3 * fast / n:9.3f} ({1e3 * fast_min / n:6.3f})"
            f" {1e3 * ref / n:12.2f} ({1e3 * ref_min / n:7.2f}) {ref / fast:7.1f}x"
            f" ({ref_min / fast_min:4.1f}x)"
        )

    with tempfile.TemporaryDirectory() as tmp:
        copies = []
        for i in range(args.copies):
            dst = Path(tmp) / f"spot3_{i:04d}.jpk-force"
            shutil.copyfile(SPOT, dst)
            copies.append(dst)
        lines += [
            "",
            f"{args.copies} copies of tests/data/{SPOT.name}, read one after the other",
            f"{'what':58s} {'curves':>6s} {'total s':>10s} {'ms/curve':>9s} {'curves/s':>9s}",
        ]
        rows = [
            ("jpk.read_jpk", read_fast),
            ("afmformats.load_data + columns", read_afmformats),
            ("afmfit load_curves (fast reader, as routed)", load_now),
            ("afmfit load_curves, afmformats only (the fall-back)", load_fallback),
        ]
        results = {}
        for (label, _), (n, med, fastest) in zip(
            rows, timed([fn for _, fn in rows], copies, args.repeat), strict=True
        ):
            results[label] = (med, fastest)
            lines.append(
                f"{label:58s} {n:6d} {med:6.3f} ({fastest:5.3f}) {1e3 * med / n:6.2f}"
                f" {n / med:9.0f}"
            )
        lines += [
            "",
            "speed-up (medians; fastest runs in brackets): reading "
            f"{ratio(results, rows[1][0], rows[0][0])}; afmfit loading step "
            f"{ratio(results, rows[3][0], rows[2][0])}",
        ]
    lines.append(f"load average at the end {os.getloadavg()[0]:.1f} (other processes share "
                 "this machine: the medians absorb some of their noise, not all)")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
