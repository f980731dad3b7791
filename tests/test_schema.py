"""The row schema is the one description of a row: every field it declares is in the JSON, the
CSV, the Python API, the user guide (with the same unit) and the CLI summary (or left out of it
on purpose), and every key a fit writes is declared with its type."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

import afmfit
from afmfit.cli import main
from afmfit.cli.fit import _summary
from afmfit.fitting import diagnostics
from afmfit.fitting.schema import (
    DISPLAY,
    FIELDS,
    PARAM_KEY,
    STABLE_KEYS,
    CurveResult,
    display,
    field,
)

ROOT = Path(__file__).resolve().parent.parent
PDMS = str(ROOT / "sample_curves" / "pdms_sharp_tip.csv")  # r = 50 nm, E = 130 kPa
MAP = str(ROOT / "tests" / "data" / "fmt-jpk-fd_map2x2_extracted.jpk-force-map")
SIN = str(ROOT / "tests" / "data" / "fmt-igor-fd_SiN_FD_plot.ibw")  # adhesive retract
SPOT3 = str(ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force")
#: the unit a key's suffix names (longest suffix first)
SUFFIX = (("_J_per_m2", "J/m^2"), ("_N_per_m", "N/m"), ("_Pa", "Pa"), ("_N", "N"), ("_m", "m"))
JSON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,), "list": (list,),
              "object": (dict,)}


@pytest.fixture(scope="module")
def rows():
    """Rows covering every field: E and t deduced (t determined), r deduced, a calibration, a
    force map (curve index > 0, t not determined: a bound), a failed side stage, the adhesive
    retract fits (w deduced, w bounded), an unreadable file."""
    out = []
    out += afmfit.fit(PDMS, r=50e-9).rows
    out += afmfit.fit(PDMS, E=130e3, t=4.333e-3).rows
    out += afmfit.fit(PDMS, r=50e-9, t=4.333e-3, k_err=0.05, fit_range="0:0.25r").rows
    out += afmfit.fit(MAP, r=10e-6, sensitivity=False).rows
    with pytest.MonkeyPatch.context() as mp:  # a side stage that fails
        mp.setattr(diagnostics, "adhesion_check", lambda *a, **k: 1 / 0)
        out += afmfit.fit(PDMS, r=50e-9, t=0.0, sensitivity=False).rows
    # --adhesion: w deduced (the SiN retract), and w not determined (a bound: spot3)
    out += afmfit.fit([SIN, SPOT3], r=10e-6, t=0.0, adhesion=True, sensitivity=False).rows
    out += afmfit.fit(["no/such/file.csv"], r=1e-6).rows
    return out


def test_every_key_written_is_declared_and_every_field_is_written(rows):
    written = {k for row in rows for k in row}
    assert written - {f.name for f in FIELDS} == set(), "declare these in fitting/schema.py"
    assert {f.name for f in FIELDS} - written == set(), "no row has these fields"
    assert len({f.name for f in FIELDS}) == len(FIELDS)


def test_values_have_their_declared_types(rows):
    for row in rows:
        for k, v in row.items():
            kinds = field(k).type.split(" | ")
            if v is None:
                assert "null" in kinds, f"{k} is null in {row['file']}"
                continue
            ok = any(isinstance(v, JSON_TYPES[t]) and not isinstance(v, bool) or (
                t == "object" and isinstance(v, dict)) for t in kinds if t != "null")
            ok = ok or (isinstance(v, bool) and "boolean" in kinds)
            assert ok, f"{k} = {v!r:.60} is not {field(k).type}"


def test_the_unit_is_in_the_key():
    for f in FIELDS:
        named = next((u for s, u in SUFFIX if f.name.endswith(s)), "")
        assert named == (f.unit if f.unit in DISPLAY else ""), f.name
    assert {PARAM_KEY[p] for p in PARAM_KEY} <= {f.name for f in FIELDS}


def _guide_units() -> dict[str, str]:
    text = (ROOT / "docs" / "user-guide.md").read_text(encoding="utf-8")
    table = text[text.index("<!-- columns: start -->"):text.index("<!-- columns: end -->")]
    units = {}
    for line in table.splitlines():
        cells = line.split("|")
        if len(cells) < 4 or not cells[1].strip().startswith("`"):
            continue
        keys = re.findall(r"`([A-Za-z0-9_]+)`", cells[1])
        us = [u.strip() for u in cells[2].split(",")]
        us = us * len(keys) if len(us) == 1 else us
        assert len(us) == len(keys), line
        for k, u in zip(keys, us, strict=True):
            units[k] = "" if u in ("—", "SI") else u
    return units


def test_the_guide_documents_every_field_with_its_unit():
    units = _guide_units()
    for f in FIELDS:
        assert f.name in units, f"docs/user-guide.md does not document {f.name}"
        assert units[f.name] == f.unit, f"{f.name}: guide says {units[f.name]!r}, schema {f.unit!r}"


def test_json_and_csv_carry_every_field_in_the_schema_order(rows, tmp_path):
    runner = CliRunner()
    res = runner.invoke(main, ["fit", PDMS, "--r", "50e-9", "--json"])
    assert res.exit_code == 0, res.output
    [row] = json.loads(res.output)
    assert list(row) == [f.name for f in FIELDS]  # every field, in the schema's order
    assert row == rows[0]
    out = tmp_path / "rows.csv"
    afmfit.api.FitResults(rows).to_csv(out)
    with open(out, newline="", encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    assert tuple(header[:len(STABLE_KEYS)]) == STABLE_KEYS
    assert set(header) == {f.name for f in FIELDS}


def test_the_api_has_every_field_as_an_attribute_with_its_unit(rows):
    results = afmfit.api.FitResults(rows)
    frame_cols = set(results.to_dataframe().columns)
    for f in FIELDS:
        attr = getattr(CurveResult, f.name)
        assert isinstance(attr, property) and f.meaning in attr.__doc__
        if f.unit:
            assert f"({f.unit})" in attr.__doc__
        assert f.name in frame_cols
        for res in results:
            v = getattr(res, f.name)
            assert v == res.row.get(f.name) or (v == [] and res.row.get(f.name) is None)
    assert CurveResult.from_dict(rows[0]).to_dict() == rows[0]


def _shown(f, rows) -> list[str]:
    """The summaries of the rows where field f has a value."""
    out = []
    for row in rows:
        v = row.get(f.name)
        if v in (None, [], {}) or (f.name == "curve" and v == 0):
            continue
        if f.name in ("quality", "quality_reasons") and row.get("error"):
            continue  # a failed row's verdict is its ERROR line (its quality is "failed")
        if f.name == "sneddon_interval_E_Pa":  # shown when a fit stopped after Sneddon's
            row = dict(row, error="stopped", error_stage="model")
        out.append("\n".join(_summary(row)))
    return out


def test_the_summary_shows_every_field_not_left_out_with_its_unit(rows):
    for f in FIELDS:
        if f.summary is None:  # left out of the summary on purpose
            continue
        texts = _shown(f, rows)
        assert texts, f"no row has {f.name}"
        for row, text in zip([r for r in rows if r.get(f.name) not in (None, [], {})
                              and not (f.name == "curve" and r[f.name] == 0)
                              and not (f.name in ("quality", "quality_reasons")
                                       and r.get("error"))], texts,
                             strict=True):
            v = row[f.name]
            if f.name == "error" and v.startswith(row["file"] + ": "):
                # the ERROR line names the file first and does not repeat it
                assert text.startswith(row["file"] + ": ERROR ") and text.count(row["file"]) == 1
                v = v[len(row["file"]) + 2:]
            assert f.summary.format(value=v) in text, (f.name, text)
            if f.unit in DISPLAY:  # in the unit that suits the value (an interval: its value's)
                of = row.get(f.name.replace("interval_", "", 1), v[-1]) if isinstance(
                    v, list) else v
                scale, unit = display(f.unit, v[-1] if of is None else of)
                want = (f"[{v[0] * scale:.4g}, {v[1] * scale:.4g}]" if isinstance(v, list)
                        else f"{f.summary}{v * scale:.4g} {unit}")
                assert want in text, (f.name, want, text)
                if isinstance(v, list):  # the interval follows the value in its unit
                    assert re.search(rf"\d {re.escape(unit)} \[", text), (f.name, text)


def _page_texts(fig) -> list[str]:
    from matplotlib.text import Text

    return [t.get_text() for t in fig.findobj(Text)]


def test_the_report_lists_every_field_with_its_unit(rows):
    """The report's appendix page of a curve lists each field of its row, the value in the
    field's schema unit (SI prefixed) and the meaning with the unit beside it."""
    import matplotlib.pyplot as plt

    from afmfit.reporting.appendix import row_page
    from afmfit.reporting.formatting import value_text

    seen = set()
    for i, row in enumerate(rows):
        fig = row_page(i, row)
        texts = _page_texts(fig)
        plt.close(fig)
        for f in FIELDS:
            if f.name not in row:
                continue
            seen.add(f.name)
            assert f.name in texts, (i, f.name)
            shown = value_text(row[f.name], f.unit)
            assert shown.split()[0] in " ".join(texts), (i, f.name, shown)
            meaning = f.meaning + (f" ({f.unit})" if f.unit else "")
            assert meaning.replace(" ", "") in "".join(texts).replace(" ", ""), f.name
            v = row[f.name]
            if f.unit and isinstance(v, (int, float)):
                # the value in the field's unit: 5.012 kPa is E_Pa / 1e3 with a k prefix
                num, unit = shown.split()
                assert unit.endswith(f.unit), (f.name, shown)
                prefix = {"": 1.0, "k": 1e3, "M": 1e6, "G": 1e9, "m": 1e-3, "µ": 1e-6,
                          "n": 1e-9, "p": 1e-12, "f": 1e-15}[unit[:-len(f.unit)]]
                assert float(num) * prefix == pytest.approx(v, rel=5e-4), (f.name, shown)
            if f.unit and isinstance(v, list) and v and v[0] is not None:
                assert shown.endswith(f.unit) or shown.endswith(f.unit + "]"), (f.name, shown)
    assert seen == {f.name for f in FIELDS}


def test_the_csv_reads_back_to_the_rows(rows, tmp_path):
    """afmfit fit --out is read back (for afmfit report) with every value in its type."""
    from afmfit.fitting.schema import read_csv, write_csv
    from afmfit.reporting import load_rows

    path = tmp_path / "rows.csv"
    write_csv(rows, path)
    back = load_rows(path)
    assert len(back) == len(rows)
    for row, got in zip(rows, back, strict=True):
        assert {k: v for k, v in got.items() if v is not None} == \
            {k: v for k, v in row.items() if v not in (None, "")}
    assert read_csv(path) == back


def test_the_summary_shows_a_value_in_the_unit_that_suits_it():
    """A 10 µm tip as 10 µm (1e+04 nm until 2026-12-22), 50 nm as 50 nm, a value that would
    print as 1000 in the next unit up; E from Pa to GPa; t and w always in mN/m and mJ/m^2;
    no value: the first unit."""
    cases = [("m", 10e-6, "µm"), ("m", 50e-9, "nm"), ("m", 999.96e-9, "µm"),
             ("m", 999.94e-9, "nm"), ("m", 2.5, "mm"), ("Pa", 800.0, "Pa"),
             ("Pa", 14.82e3, "kPa"), ("Pa", 2.5e6, "MPa"), ("Pa", 160e9, "GPa"),
             ("Pa", 5e12, "GPa"), ("N/m", 0.07, "mN/m"), ("N/m", 5.0, "mN/m"),
             ("N", 26.65e-12, "pN"), ("N", 3.95e-9, "nN"), ("J/m^2", 0.02, "mJ/m^2"),
             ("m", None, "nm"), ("Pa", float("nan"), "Pa")]
    for unit, value, shown in cases:
        scale, got = display(unit, value)
        assert got == shown, (unit, value, got)
        assert dict((u, s) for s, u in DISPLAY[unit])[got] == scale
    # a real curve: the spot3 JPK file with a 10 µm tip, its contact point at 18 µm
    data = Path(__file__).parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
    (row,) = afmfit.fit(str(data), r=10e-6, sensitivity=False).rows  # t not determined
    text = "\n".join(_summary(row))
    assert "r = 10 µm" in text
    assert f"contact point = {row['contact_point_m'] * 1e6:.4g} µm" in text
    assert f"E = {row['E_Pa'] * 1e-3:.4g} kPa [" in text
    b = row["bound"]  # t not determined: its upper bound, in mN/m; or none in the table
    assert f"bound: t <= {b['value'] * 1e3:.4g} mN/m (95 %)" in text
    none = "\n".join(_summary(dict(row, bound=dict(b, value=None))))
    assert "bound: no upper bound on t was found (95 %; the warnings say why)" in none


def test_the_cli_spool_writes_the_csv_of_its_rows(rows, tmp_path):
    """``afmfit fit --out``'s spool (rows pickled beside the output, the columns kept as they
    come, read back once) writes the CSV, byte for byte, that write_csv writes from the rows
    themselves; a key that first appears in a later row gets its column, empty before."""
    from afmfit.cli.fit import _Spool
    from afmfit.fitting.schema import write_csv

    batch = [dict(r) for r in rows] + [dict(rows[0], plugin_param_Pa=1.5e3), dict(rows[-1])]
    out = tmp_path / "out.csv"
    spool = _Spool(out)
    for row in batch:
        spool.add(row)
    spool.finish()
    write_csv(spool.rows(), out, columns=spool.columns)
    spool.remove()
    ref = tmp_path / "ref.csv"
    write_csv(batch, ref)
    assert out.read_bytes() == ref.read_bytes()
    assert spool.columns[-1] == "plugin_param_Pa" and not (tmp_path / "out.csv.rows.tmp").exists()
