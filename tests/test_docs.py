"""The user guide tells the truth: its worked example prints what it shows, and every key a fit
writes is in its table of output columns."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

import afmfit

ROOT = Path(__file__).resolve().parent.parent
GUIDE = ROOT / "docs" / "user-guide.md"


def _between(text: str, start: str, end: str) -> str:
    i = text.index(start) + len(start)
    return text[i:text.index(end, i)]


def test_worked_example_prints_what_the_guide_shows(monkeypatch):
    text = GUIDE.read_text(encoding="utf-8")
    block = _between(text, "<!-- example: start -->", "<!-- example: end -->")
    code = _between(block, "```python\n", "```")
    shown = _between(block.split("<!-- example: output -->")[1], "```text\n", "```")
    monkeypatch.chdir(ROOT)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(GUIDE), "exec"), {})  # noqa: S102 - the guide's own example
    assert shown.count("\n") >= 5, "the guide's example output was not found"
    assert out.getvalue() == shown


def _documented_keys() -> set[str]:
    table = _between(GUIDE.read_text(encoding="utf-8"), "<!-- columns: start -->",
                     "<!-- columns: end -->")
    keys = set()
    for line in table.splitlines():
        cells = line.split("|")
        if len(cells) > 2:
            keys |= set(re.findall(r"`([A-Za-z0-9_]+)`", cells[1]))
    return keys


@pytest.fixture(scope="module")
def rows():
    pdms = str(ROOT / "sample_curves" / "pdms_sharp_tip.csv")
    out = []
    out += afmfit.fit(pdms, r=50e-9, t=4.333e-3, k_err=0.05, fit_range="0:0.25r").rows
    out += afmfit.fit(pdms, r=50e-9).rows                      # E and t from r
    out += afmfit.fit(pdms, r=50e-9, E=130e3).rows             # t
    out += afmfit.fit(pdms, E=130e3, t=4.333e-3).rows          # r
    out += afmfit.fit(pdms, r=50e-9, t=0.0, interval="profile", onset="rov").rows
    out += afmfit.fit(sorted(str(p) for p in (ROOT / "tests" / "data").iterdir()
                             if not p.name.startswith("LICENSE")), r=10e-6).rows
    out += afmfit.fit(["no/such/file.csv"], r=1e-6).rows      # an error row
    return out


def test_every_output_column_is_documented(rows):
    documented = _documented_keys()
    written = {k for row in rows for k in row}
    assert written - documented == set(), "document these in docs/user-guide.md"


def test_the_stable_columns_lead_the_csv(rows):
    from afmfit.batch import STABLE_KEYS

    cols = afmfit.api.FitResults(rows).columns()
    assert tuple(cols[:len(STABLE_KEYS)]) == STABLE_KEYS
