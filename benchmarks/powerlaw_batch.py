"""The batched power law (afmfit/fitting/powerlaw_many.py) against the reference curve by
curve, and what a curve fitted alone pays for it.

    OMP_NUM_THREADS=1 python benchmarks/powerlaw_batch.py [--repeat 20] [--out FILE]

1. ms per curve of the power law on the requests the fits of 32 spot3 JPK copies (t = 0) and
   32 simulated CSV curves (fit_speed.py's scene, t given) make: the reference
   (:func:`afmfit.fitting.fits.powerlaw`'s steps on the window: ``reference.powerlaw_fit``,
   the sandwich errors, the contact error), each request as a batch of one, and all of them
   as one batch; the best of `--repeat` runs. The baseline: the reference, in the same run.
2. Function calls (Python and C, counted with ``sys.setprofile``; load-independent) of one
   ``fit_one`` of the spot3 curve at t = 0 and of the PDMS sample with t given, and of its
   power law alone (the batch of one against the reference's steps).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))


def _requests(curves, settings):
    from afmfit.fitting import many
    from afmfit.fitting import powerlaw_many as plm

    made = []
    real = plm.powerlaw_many

    def recording(reqs):
        reqs = list(reqs)
        made.extend(reqs)
        return real(reqs)

    plm.powerlaw_many = recording
    try:
        many.fit_many(curves, settings)
    finally:
        plm.powerlaw_many = real
    return made


def _reference(rq):
    """fits.powerlaw's steps on the request's window (no Prepared to rebuild)."""
    from afmfit import reference
    from afmfit.fitting import fits
    from afmfit.fitting.data import _Data

    m = (rq.delta > 0) & (rq.delta <= rq.delta_max)
    fit = fits._robust_errors(reference.powerlaw_fit(rq.delta[m], rq.f[m]), rq.delta[m], rq.f[m])
    se = rq.contact_se_m
    if se is not None and se > 0:
        d = _Data(rq.label, -rq.delta, rq.f, 1.0, None)
        fit = fits._with_contact_error(fit, d, 0.0, se, rq.delta_max)
    return fit


def _best(fn, repeat: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _calls(fn) -> int:
    n = [0]

    def prof(frame, event, arg):
        if event in ("call", "c_call"):
            n[0] += 1

    sys.setprofile(prof)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return n[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--out", help="also write the table to this file")
    args = ap.parse_args(argv)
    import os
    import tempfile

    import fit_speed as fs

    from afmfit.curves import load_curves
    from afmfit.fitting import FitSettings
    from afmfit.fitting.powerlaw_many import powerlaw_many
    from afmfit.fitting.row import fit_one

    lines = [f"# powerlaw_batch.py --repeat {args.repeat}, "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
             f"{os.getloadavg()[0]:.2f} at start"]
    tmp = Path(tempfile.mkdtemp(prefix="afmfit_plbatch_"))
    t = fs.make_sim(tmp, 32)
    cases = [("spot3 JPK x 32, t = 0", [c for _ in range(32) for c in load_curves(str(fs.JPK))],
              FitSettings(r=10e-6, t=0.0).with_table()),
             ("32 simulated CSVs, t given",
              [c for f in sorted(tmp.glob("*.csv")) for c in load_curves(str(f))],
              FitSettings(r=fs.R, t=t).with_table())]
    lines.append("1. the power law, ms per curve (best of the runs)")
    lines.append(f"   {'case':34s} {'reference':>10s} {'batch of 1':>11s} {'one batch':>10s}")
    for title, curves, settings in cases:
        reqs = _requests(curves, settings)
        n = len(reqs)
        ref = _best(lambda reqs=reqs: [_reference(r) for r in reqs], args.repeat) / n
        one = _best(lambda reqs=reqs: [powerlaw_many([r]) for r in reqs], args.repeat) / n
        all_ = _best(lambda reqs=reqs: powerlaw_many(reqs), args.repeat) / n
        lines.append(f"   {title:34s} {1e3 * ref:10.3f} {1e3 * one:11.3f} {1e3 * all_:10.3f}"
                     f"   ({n} curves; one batch {ref / all_:.1f}x the reference)")
    lines.append("2. function calls of one curve fitted alone (fit_one), load-independent")
    for title, path, kw in (("spot3 JPK, r = 10 um, t = 0", fs.JPK, {"r": 10e-6, "t": 0.0}),
                            ("PDMS sample, r = 50 nm, t given", fs.SAMPLE,
                             {"r": 50e-9, "t": 4.333e-3})):
        (curve,) = load_curves(str(path))
        settings = FitSettings(**kw).with_table()
        fit_one(curve, settings)
        whole = _calls(lambda curve=curve, settings=settings: fit_one(curve, settings))
        (rq,) = _requests([curve], settings)
        batch1 = _calls(lambda rq=rq: powerlaw_many([rq]))
        ref = _calls(lambda rq=rq: _reference(rq))
        lines.append(f"   {title:34s} fit_one {whole} calls; its power law {batch1} "
                     f"(the reference's steps: {ref})")
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
