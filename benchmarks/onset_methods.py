"""The onset methods on every real file and sample: E at t = 0 with each held onset against
E with the contact point fitted, and which rows question their onset (the warning of
``pipeline._onset_check``: more than ``ONSET_SCAN_FACTOR`` indentation depths from the Hertz
scan's contact point).

    OMP_NUM_THREADS=1 python benchmarks/onset_methods.py [--out FILE]

r = 10 µm for the vendor files, the header's r for the samples; t = 0 (Sneddon). Printed per
curve and method: E, its ratio to the fitted-contact E, whether the row questions the onset
and by how many indentation depths; then per method the curves questioned and the smallest
E ratio (as a factor >= 1) among them, and the largest among those not questioned.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("baseline", "min-force", "rov")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the table to this file")
    args = ap.parse_args(argv)
    from afmfit import batch

    files = sorted((ROOT / "sample_curves").glob("*.csv")) + sorted(
        p for p in (ROOT / "tests" / "data").iterdir() if not p.name.startswith("LICENSE"))
    lines = [f"# onset_methods.py, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
             "t = 0, r = 10 um (vendor files) or the header's; E held-onset / E fitted-contact"]
    summary = {m: [[], []] for m in METHODS}  # questioned factors, others' factors
    for path in files:
        kw = {} if path.parent.name == "sample_curves" else {"r": 10e-6}
        ref = batch.fit_paths([str(path)], t=0.0, progress=False, **kw)
        for method in METHODS:
            rows = batch.fit_paths([str(path)], t=0.0, onset=method, progress=False, **kw)
            for row, rf in zip(rows, ref, strict=True):
                if row["error"] or rf["error"]:
                    continue
                w = [x for x in row["warnings"] if x.startswith(f"onset {method}:")]
                depths = re.search(r", ([0-9.e+-]+) times the", w[0]).group(1) if w else "-"
                ratio = row["E_Pa"] / rf["E_Pa"]
                factor = max(ratio, 1 / ratio)
                summary[method][0 if w else 1].append(factor)
                lines.append(f"{method:9s} {path.name[:44]:44s} #{row['curve'] or 0:<2d} "
                             f"E {row['E_Pa']:10.4g} Pa  fitted {rf['E_Pa']:10.4g} Pa  "
                             f"{ratio:6.3f}x  questioned: {'yes' if w else 'no':3s} {depths}")
    for m, (q, other) in summary.items():
        lines.append(f"{m}: {len(q)} of {len(q) + len(other)} curves questioned; E off by "
                     f"a factor >= {min(q):.2f} on those" if q else f"{m}: none questioned")
        lines.append(f"   largest factor among the others: {max(other):.2f}" if other else "")
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
