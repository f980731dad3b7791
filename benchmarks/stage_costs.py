"""Where a curve's time goes when curves are fitted together: ms per curve of each part of
:func:`afmfit.fitting.many.fit_many`, in one process.

    OMP_NUM_THREADS=1 python benchmarks/stage_costs.py [--rounds 7] [--out FILE]

Cases (the benchmarks' own): the table fit with t given of 32 distinct simulated curves
(fit_speed.py's scene), the spot3 JPK curve at t = 0 (Sneddon; 32 copies, each scanned as a
new curve), the PDMS sample with r only (E and t found; 32 copies), and the spot3 curve with
r only (16 copies), a user's first run: t is not determined, and its upper bound's profile
fits are most of the time (in "the rest" and in the parts they call).

Each timed part is a plain function that the fit calls synchronously, wrapped in a timer
(none nested in another): the batched solves (the warm-started fits, onset re-fits and
grids of up to 32 curves at once: ``stacking.solve_fit_requests``,
``refits.held_refits_many``, ``start.grids_many``), the power laws of the batch's curves
(``powerlaw_many.powerlaw_many``, fitted together since 2026-12-24), the preprocessing of
both segments (``row._preprocess``), the Hertz scan (``start._hertz_scan_uncached``), the
onset guesses of the starting grid (``data._onset_guesses_of``), each fit's result
(``modelfit._result``: final residuals, covariance, intervals), the quality verdict, the
apparent E, the adhesion, and the row (``row._row``). "the rest" is the whole time less
these: the fits' own Python between the solves (starts, quick-start checks, grids, windows,
the steps' bookkeeping, the power law's windows and verdict). The round with the least
total time of `--rounds` is printed.

Then the per-curve floor: the spot3 case (t = 0) on every k-th point of the curve (2000, 1000,
400 and 200 points, both segments), untimed parts, and the straight line through ms per curve
against points: its intercept is what a curve costs whatever its length (the Python of the
stages, paid curve by curve), its slope the arithmetic per point. ``--floor-only``: only this.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

PARTS = [
    ("batched solves", "afmfit.fitting.stacking", "solve_fit_requests"),
    ("batched solves", "afmfit.fitting.refits", "held_refits_many"),
    ("batched solves", "afmfit.fitting.start", "grids_many"),
    ("power law (the batch's, together)", "afmfit.fitting.powerlaw_many", "powerlaw_many"),
    ("preprocessing (both segments)", "afmfit.fitting.row", "_preprocess"),
    ("Hertz scan", "afmfit.fitting.start", "_hertz_scan_uncached"),
    ("onset guesses of the grid", "afmfit.fitting.data", "_onset_guesses_of"),
    ("fit results (covariance, intervals)", "afmfit.fitting.modelfit", "_result"),
    ("quality verdict", "afmfit.fitting.pipeline", "_quality"),
    ("apparent E", "afmfit.fitting.pipeline", "_apparent_E"),
    ("adhesion", "afmfit.fitting.pipeline", "_adhesion"),
    ("the row", "afmfit.fitting.row", "_row"),
]


def _cases():
    import tempfile

    import fit_speed as fs

    from afmfit import reference
    from afmfit.curves import load_curves

    tmp = Path(tempfile.mkdtemp(prefix="afmfit_stages_"))
    t = fs.make_sim(tmp, 32)
    sim = [c for f in sorted(tmp.glob("*.csv")) for c in load_curves(str(f))]
    assert abs(t - fs.TAU * fs.R * float(reference.reduced_modulus(fs.E, fs.NU))) < 1e-15
    return [
        ("table fit, t given, 32 simulated curves", sim, {"r": fs.R, "t": t}),
        ("Sneddon, t = 0, spot3 JPK (32 copies)",
         [c for _ in range(32) for c in load_curves(str(fs.JPK))], {"r": 5e-6, "t": 0.0}),
        ("r only (E and t found), PDMS sample (32 copies)",
         [c for _ in range(32) for c in load_curves(str(fs.SAMPLE))], {"r": fs.R}),
        ("r only, spot3 JPK, r = 10 um (16 copies): t not determined, its bound",
         [c for _ in range(16) for c in load_curves(str(fs.JPK))], {"r": 10e-6}),
    ]


def _timed(spent: dict):
    """Wrap every part in a timer adding to `spent`; returns the undo list."""
    import importlib

    saved = []
    for label, mod_name, fn_name in PARTS:
        mod = importlib.import_module(mod_name)
        real = getattr(mod, fn_name)

        def wrapper(*a, _real=real, _label=label, **k):
            t0 = time.perf_counter()
            try:
                return _real(*a, **k)
            finally:
                spent[_label] += time.perf_counter() - t0

        setattr(mod, fn_name, wrapper)
        saved.append((mod, fn_name, real))
    return saved


def _every(curve, k: int):
    """`curve` on every k-th point of each segment."""
    import dataclasses

    from afmfit.curves.curve import _ARRAY_FIELDS

    def cut(seg):
        if seg is None:
            return None
        return dataclasses.replace(seg, **{n: getattr(seg, n)[::k] for n in _ARRAY_FIELDS
                                           if getattr(seg, n) is not None})

    return dataclasses.replace(curve, approach=cut(curve.approach), retract=cut(curve.retract))


def floor_lines(rounds: int) -> list[str]:
    """ms per curve of fit_many on the spot3 curve (t = 0) against its number of points."""
    import fit_speed as fs
    import numpy as np

    from afmfit.curves import load_curves
    from afmfit.fitting import FitSettings, many

    settings = FitSettings(r=5e-6, t=0.0).with_table()
    spot3 = load_curves(str(fs.JPK))[0]
    pts, ms = [], []
    lines = ["per-curve floor: Sneddon, t = 0, spot3 JPK on every k-th point (32 copies), "
             "best of the rounds"]
    for k in (1, 2, 5, 10):
        curves = [_every(spot3, k) for _ in range(32)]
        many.fit_many(curves, settings)  # warm-up
        best = np.inf
        for _ in range(rounds):
            t0 = time.perf_counter()
            rows = many.fit_many(curves, settings)
            best = min(best, time.perf_counter() - t0)
        if any(r.get("error") for r in rows):
            raise SystemExit(f"spot3 every {k}-th point: a fit failed")
        pts.append(len(curves[0].approach))
        ms.append(1e3 * best / len(curves))
        lines.append(f"   k = {k:2d}: {pts[-1]:5d} points  {ms[-1]:6.2f} ms a curve "
                     f"(E = {rows[0]['E_Pa']:.1f} Pa)")
    slope, icpt = np.polyfit(pts, ms, 1)
    lines.append(f"   line through them: {icpt:.2f} ms a curve + {1e3 * slope:.2f} us a point "
                 f"(at 2000 points {100 * icpt / (icpt + 2000 * slope):.0f} % is the intercept)")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--floor-only", action="store_true", help="only the per-curve floor")
    ap.add_argument("--out", help="also write the table to this file")
    args = ap.parse_args(argv)
    import os

    from afmfit.fitting import FitSettings, many

    lines = [f"# stage_costs.py --rounds {args.rounds}, "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
             f"{os.getloadavg()[0]:.2f} at start; fit_many in one process, ms per curve, "
             "the round with the least total"]
    for title, curves, kw in ([] if args.floor_only else _cases()):
        settings = FitSettings(**kw).with_table()
        many.fit_many(curves, settings)  # warm-up
        best = None
        for _ in range(args.rounds):
            spent: dict = defaultdict(float)
            saved = _timed(spent)
            try:
                t0 = time.perf_counter()
                rows = many.fit_many(curves, settings)
                total = time.perf_counter() - t0
            finally:
                for mod, name, real in saved:
                    setattr(mod, name, real)
            if any(r.get("error") for r in rows):
                raise SystemExit(f"{title}: a fit failed")
            if best is None or total < best[0]:
                best = (total, dict(spent))
        total, spent = best
        n = len(curves)
        lines.append(f"{title}: {1e3 * total / n:.2f} ms a curve")
        rest = total - sum(spent.values())
        for label in dict.fromkeys(label for label, _, _ in PARTS):
            v = spent.get(label, 0.0)
            lines.append(f"   {label:38s} {1e3 * v / n:6.2f} ms  {100 * v / total:5.1f} %")
        lines.append(f"   {'the rest (the fits between solves)':38s} {1e3 * rest / n:6.2f} ms  "
                     f"{100 * rest / total:5.1f} %")
    lines += floor_lines(args.rounds)
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
