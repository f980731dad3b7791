"""Rows before and after a refactor: fit every sample curve and tests/data file, compare.

A refactor that must not change behaviour (issue 12: "the same rows on the sample curves and
tests/data before and after, to 1e-10") is checked by writing the rows of the old code once
and comparing the new code's rows against them::

    python benchmarks/rows_unchanged.py --write benchmarks/results/rows_v0.2.0.json   # old code
    python benchmarks/rows_unchanged.py --compare benchmarks/results/rows_v0.2.0.json # new code

``benchmarks/results/rows_2026-12-20.json`` holds the rows of main after the adhesion, start-up
and re-fit changes (v0.2.0's file differs from them by the deliberate changes the CHANGELOG
lists); ``rows_2026-12-22.json`` after the engine changes of that day (interior E and t within
1.3e-8 of 2026-12-20's, 8 bound-running r+t rows at a lower residual, none higher) and the
onset sensitivity of the reported fit (18 rows reported at t = 0, the new key
``sneddon_contact_point_m``); ``rows_2026-12-22_powerlaw.json`` after the power law's
variable projection (a, b and their errors within 4e-11 of ``rows_2026-12-22_speed.json``,
every other number bitwise); ``rows_2026-12-22_plverdict.json`` after the power law's
verdict against b's physical range (43 rows' eq. 3 message replaced by it, every number
bitwise); ``rows_2026-12-22_lowtau.json`` after the table's exact derivatives below tau_min
(central differences before: E, t, their intervals and bounds within 1e-10; a power law's
a and se_a, a likelihood ratio and two contact-point errors within 6e-10; 33 numbers of
correlation matrices of fits whose t ran to its bound within 7e-6 (the largest where
|corr| = 1, the others within 1.6e-7); the
chi-square and contact-point error of a qi-data curve fitted to 1e-19 of its noise, within
3.5e-3); ``rows_2026-12-22_tbound.json`` after the profile fits of t's bound skip their
grid of contact points below the threshold (5 bounds within 2.3e-13, every other number
bitwise); ``rows_2026-12-22_joint.json`` after a joint E–t fit whose quick fit reaches the
Sneddon fit's RSS skips its grid (4 r-only rows of real JPK curves, t not determined: the
contact point within 8.4e-11, E and the bounds within 1e-10, the power law and apparent E
computed from that contact point within 2.1e-7; benchmarks/joint_accept.py for curves a
sphere does not describe); ``rows_2026-12-24.json`` in a fresh environment (numpy 2.4.6,
scipy 1.17.1), where the code of ``rows_2026-12-22_joint.json`` already differed from it in
2574 numbers, all but 28 within 1e-9 (the 28: correlation entries of near-singular fits and
the chi-square of a qi-data curve fitted to 1e-19), after the seventh session's deliberate
changes (CHANGELOG): the messages (σ², percentages, the adhesion advice), correlations
clipped to [-1, 1], one r-only curve of the reference-points map whose t the likelihood ratio
determines (4.4 σ² > 3.8 σ²; before reported at t = 0; its profile interval's ends bisected),
and one qi-data bound no higher than the t = 0 fit's upper end; ``rows_2026-12-24_c1.json``
after the table's extension below tau_min joins the grid in slope (C1): of the 144 rows only
fits whose t passes below tau_min change, E within 1.7e-5 (the reference-points map's r-only
curve 2, its tau off the tau_min seam: 1.000e-4 -> 9.22e-5, its t and t interval by up to 50 %),
t's bounds within 6.7e-5, contact points within 7.7e-6, and the onset sensitivity of one
2x2-map row whose t runs to its bound; ``rows_2026-12-24_coverage.json`` after t's bound is
its profile's crossing (23 bounds, +0.3 to +15.6 %, one −3.6 %), an undetermined t's E interval
reaches down to the E at t's bound (4 qi-data rows, whose fit there runs E to its floor; on the
other files that E lies inside the t = 0 fit's robust interval), and a t rejecting t = 0 by less
than 100 σ² gets the profile interval (5 rows); ``rows_2026-12-24_hac.json`` after the
prewhitened long-run covariance for correlated residuals (the sample curves' white noise keeps
HC1 where their model fits: intervals within 1e-13, t's test threshold now times t's variance
inflation (up to 1.42) where it is above 1; their r+t rows, fitted with a t far from their
own, misfit with correlated residuals and widen; every real file's intervals widen, by a variance
inflation of 26–3300, and 3 t and 8 E become bounds), the extension below tau_min bent
flat at tau = 0 instead of the quadratic of ``rows_2026-12-24_c1.json``, t's inflation from its
column in t and E's interval with t not determined from the lowest of the E at t's bound and
the joint fit's lower end (0 where E runs to its floor), and the power law's standard errors
from the sandwich covariance too, with the contact point's error in them (se_a, se_b of every
row with a free contact; the b-range messages of 45 rows and more); ``rows_2026-12-24_bound.json``
after t's bound became the crossing's upper side, the point of its last profile fit (the 20
bounds of t up 0.003–0.49 %, within BOUND_LN_TOL; the E intervals' lower ends taken from that fit,
down by up to 5e-4), the power law's contact re-fits warm-started (se_a, se_b within 3e-14)
and the profile fits' E started from their nearest neighbour (within 5e-9);
``rows_2026-12-24_powerlaw.json`` after the power laws of a batch's curves were fitted
together (``fitting/powerlaw_many.py``: a and b within 5e-14, tau_eq3 3e-13, se_a and se_b
1.2e-7, nothing else moved): compare a refactor against the newest snapshot.

Four settings per file: r only (E and t deduced), r + t, r + E, and the file's own defaults
(r from the header where there is one). Every number is compared to ``--rtol`` relative
(default 1e-10, with 1e-300 absolute so that exact zeros stay exact); strings exactly, except
the keys listed in ``VOLATILE`` (versions, timings). Keys added or removed are listed
separately: a refactor that adds a field is reported, not failed, with ``--allow-new``.
``--summary`` adds a table per key (rows and numbers that differ, the largest relative change
and where); ``--rows FILE`` compares rows written earlier with ``--write`` instead of fitting.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: keys whose values legitimately change between runs or versions
VOLATILE = {"afmfit_version", "version", "elapsed_s", "wall_time_s"}
SETTINGS = {
    "r": dict(r=10e-6),
    "r+t": dict(r=10e-6, t=0.03),
    "r+E": dict(r=10e-6, E=100e3),
    "defaults": dict(),
}


def _files() -> list[Path]:
    sample = sorted((ROOT / "sample_curves").glob("*.csv"))
    data = sorted(p for p in (ROOT / "tests" / "data").iterdir()
                  if p.is_file() and not p.name.startswith(("LICENSE", "README")))
    return sample + data


def _relative(obj):
    """`obj` with this checkout's absolute path written as ``<ROOT>`` (checkouts differ)."""
    if isinstance(obj, str):
        return obj.replace(str(ROOT), "<ROOT>")
    if isinstance(obj, dict):
        return {k: _relative(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_relative(v) for v in obj]
    return obj


def collect() -> dict[str, list[dict]]:
    """All rows, keyed by ``"<file>|<setting>"`` (file relative to the repository)."""
    import afmfit

    out = {}
    for path in _files():
        rel = str(path.relative_to(ROOT))
        for name, kw in SETTINGS.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    rows = afmfit.fit(str(path), **kw).rows
                except afmfit.AfmfitError as exc:  # settings no curve can use: a result too
                    rows = [{"batch_error": str(exc)}]
            for row in rows:
                row["file"] = rel
            out[f"{rel}|{name}"] = _relative(rows)
            print(f"{rel:70s} {name:9s} {len(rows)} rows", file=sys.stderr)
    return out


def _diff(a, b, rtol: float, where: str, diffs: list, allow_new: bool) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in VOLATILE:
                continue
            if k not in a:
                if not allow_new:
                    diffs.append(f"{where}.{k}: new key (value {b[k]!r:.80})")
                continue
            if k not in b:
                diffs.append(f"{where}.{k}: key removed (was {a[k]!r:.80})")
                continue
            _diff(a[k], b[k], rtol, f"{where}.{k}", diffs, allow_new)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            diffs.append(f"{where}: length {len(a)} -> {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff(x, y, rtol, f"{where}[{i}]", diffs, allow_new)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) \
            and not isinstance(a, bool) and not isinstance(b, bool):
        if math.isnan(a) and math.isnan(b):
            return
        if not math.isclose(a, b, rel_tol=rtol, abs_tol=1e-300):
            rel = abs(a - b) / max(abs(a), abs(b), 1e-300)
            diffs.append(f"{where}: {a!r} -> {b!r} (rel {rel:.2e})")
    elif a != b:
        diffs.append(f"{where}: {a!r:.100} -> {b!r:.100}")


def compare(before: dict, after: dict, rtol: float, allow_new: bool) -> list[str]:
    """Every difference between two collections of rows, as one line each."""
    diffs: list[str] = []
    for key in sorted(set(before) | set(after)):
        if key not in after:
            diffs.append(f"{key}: missing now")
        elif key not in before:
            diffs.append(f"{key}: not in the snapshot")
        else:
            _diff(before[key], after[key], rtol, key, diffs, allow_new)
    return diffs


def summary(diffs: list[str]) -> str:
    """Per key (list indices dropped): rows that differ, numbers that differ, the largest
    relative change, and the row where it is."""
    import re

    per: dict[str, list] = {}
    for line in diffs:
        where, _, what = line.partition(": ")
        row, _, path = where.partition("]")
        key = re.sub(r"\[\d+\]", "[]", path.lstrip("."))
        m = re.search(r"\(rel ([0-9.e+-]+)\)$", what)
        rel = float(m.group(1)) if m else math.inf
        ent = per.setdefault(key, [set(), 0, 0.0, ""])
        ent[0].add(row)
        ent[1] += 1
        if rel >= ent[2]:
            ent[2], ent[3] = rel, row + "]"
    lines = [f"{'key':44s} {'rows':>5s} {'numbers':>8s} {'max rel':>9s}  where"]
    for key, (rows, n, rel, where) in sorted(per.items(), key=lambda kv: -kv[1][2]):
        lines.append(f"{key:44.44s} {len(rows):5d} {n:8d} {rel:9.2e}  {where}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path, help="write the rows of this code to this JSON file")
    g.add_argument("--compare", type=Path, help="compare the rows of this code with this file")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--allow-new", action="store_true", help="new keys are not differences")
    ap.add_argument("--summary", action="store_true",
                    help="also print, per key, how many rows differ and the largest change")
    ap.add_argument("--rows", type=Path, default=None,
                    help="compare the rows written in this file instead of fitting again")
    args = ap.parse_args(argv)
    rows = json.loads(args.rows.read_text()) if args.rows else collect()
    if args.write:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(json.dumps(rows, indent=1, sort_keys=True, default=str))
        print(f"wrote {sum(len(v) for v in rows.values())} rows to {args.write}")
        return 0
    before = json.loads(args.compare.read_text())
    after = json.loads(json.dumps(rows, default=str))
    diffs = compare(before, after, args.rtol, args.allow_new)
    n = sum(len(v) for v in after.values())
    for line in diffs[:200]:
        print(line)
    print(f"{n} rows, {len(diffs)} differences at rtol {args.rtol:g}"
          + (" (first 200 shown)" if len(diffs) > 200 else ""))
    if args.summary:
        print(summary(diffs))
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
