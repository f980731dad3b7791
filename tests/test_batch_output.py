"""What `afmfit fit` prints for a batch: a line per curve past a few curves, a closing summary
(counts, median and IQR of each deduced value) computed from the rows themselves; --quiet
prints the summary only; blocks for a few curves."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from click.testing import CliRunner

from afmfit.cli import main
from afmfit.cli.fit import BLOCK_MAX
from afmfit.fitting.schema import display

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = sorted(str(p) for p in (ROOT / "sample_curves").glob("*.csv"))
BAD = str(ROOT / "no_such_file.csv")


def _run(*args):
    res = CliRunner().invoke(main, ["fit", *args, "--no-sensitivity"])
    return res


def test_batch_lines_and_summary(tmp_path):
    files = SAMPLES + [SAMPLES[0], BAD]
    assert len(files) > BLOCK_MAX
    rows = json.loads(_run(*files, "--json", "--quiet").stdout)
    res = _run(*files)
    assert res.exit_code == 1  # one failed
    lines = res.stdout.splitlines()
    assert len(lines) >= len(rows) + 1
    for row, line in zip(rows, lines, strict=False):
        assert line.startswith(row["file"])
        if row["error"]:
            assert "ERROR" in line
        else:
            scale, unit = display("Pa", row["E_Pa"])  # the unit that suits the value
            assert f"E = {row['E_Pa'] * scale:.4g} {unit}" in line
    summary = lines[len(rows):]
    n_bad = sum(1 for r in rows if r["error"])
    assert summary[0] == (f"{len(rows)} curves: {len(rows) - n_bad} fitted "
                          f"({sum(1 for r in rows if r.get('quality') == 'poor')} flagged poor)"
                          f", {n_bad} failed")
    es = [r["E_Pa"] for r in rows if not r["error"] and "E" in r["solved_for"]]
    q1, med, q3 = statistics.quantiles(es, n=4, method="inclusive")
    scale, unit = display("Pa", med)  # the quartiles in the median's unit
    assert summary[1] == (f"  E: median {med * scale:.4g} {unit}, IQR [{q1 * scale:.4g}, "
                          f"{q3 * scale:.4g}] over {len(es)} curves")
    quiet = _run(*files, "--quiet")
    assert quiet.stdout.splitlines() == summary


def test_few_curves_get_blocks():
    res = _run(SAMPLES[0])
    assert res.exit_code == 0
    assert "solved for" in res.stdout.splitlines()[0]
    assert "curves:" not in res.stdout


def _reader_leaves_after_one_line(cmd) -> tuple[int, str]:
    """Run `cmd`, read one line of its stdout and close the pipe (as ``| head -1`` does)."""
    import subprocess

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    proc.wait(timeout=300)
    return proc.returncode, err


def test_a_reader_that_leaves_costs_no_out_file(tmp_path):
    """``afmfit fit FILES --out x.csv | head -1``: the rows printed are a view of the file;
    when the reader goes, the batch goes on and writes the whole file (no spool, no journal
    left). Without --out there is nobody to fit for: it stops, exit 1. Never a traceback."""
    import csv
    import shutil
    import sys

    for i in range(BLOCK_MAX + 10):
        shutil.copy(SAMPLES[2], tmp_path / f"c{i:03d}.csv")
    files = sorted(str(p) for p in tmp_path.glob("c*.csv"))
    out = tmp_path / "x.csv"
    cmd = [sys.executable, "-m", "afmfit", "fit", *files, "--r", "50e-9", "--t", "4.333e-3",
           "--no-sensitivity"]
    code, err = _reader_leaves_after_one_line([*cmd, "--out", str(out)])
    assert code == 0 and "Traceback" not in err and "Error" not in err, err
    with open(out, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["file"] for r in rows] == files and not any(r["error"] for r in rows)
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("c")) == ["x.csv"]
    code, err = _reader_leaves_after_one_line(cmd)
    assert code == 1 and "Traceback" not in err and "Error" not in err, err


def _spread(vals, key):
    """The summary's ``median …, IQR […]`` of `vals` [SI], in the median's unit."""
    med = statistics.median(vals)
    scale, unit = display(key, med)
    text = f"median {med * scale:.4g} {unit}"
    if len(vals) >= 4:
        q1, _, q3 = statistics.quantiles(vals, n=4, method="inclusive")
        text += f", IQR [{q1 * scale:.4g}, {q3 * scale:.4g}]"
    return text


def test_the_summary_counts_a_tension_not_determined_apart_with_its_bounds():
    """Real JPK and Igor curves, r only (a user's first run): on most, t is not determined
    and the row gives its upper bound. The summary's t line is over the curves that
    determine t alone, and the others are counted with the median and IQR of their bounds,
    not left out unsaid (before, a batch of 8 curves of which 1 determined t read
    't: median 61.5 mN/m over 1 curves')."""
    data = ROOT / "tests" / "data"
    files = [str(data / n) for n in (
        "fmt-jpk-fd_spot3-0192.jpk-force", "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
        "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force", "fmt-igor-fd_U3_3_p10004.ibw",
        "fmt-tab-fd_version_0.13.3.tab")]
    args = (*files, "--r", "10e-6")
    rows = json.loads(_run(*args, "--json", "--quiet").stdout)
    assert len(rows) > BLOCK_MAX and not any(r["error"] for r in rows)
    ts = [r["t_N_per_m"] for r in rows if "t" in r["solved_for"]]
    bounds = [r["bound"]["value"] for r in rows
              if r["t_N_per_m"] is None and (r["bound"] or {}).get("parameter") == "t"]
    assert ts and len(bounds) >= 4 and len(ts) + len(bounds) == len(rows)
    assert all(r["bound"]["side"] == "upper" for r in rows if r["t_N_per_m"] is None)
    summary = _run(*args, "--quiet").stdout.splitlines()
    n = len(ts)
    assert f"  t: {_spread(ts, 'N/m')} over {n} curve{'s' if n > 1 else ''}" in summary
    assert (f"  t not determined on {len(bounds)} curves: upper bounds, "
            f"{_spread(bounds, 'N/m')}") in summary
