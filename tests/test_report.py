"""`afmfit report`: the PDF opens, has the planned pages, prints the fitted values, and its pages
are not blank; a batch with a bad curve still renders and says why; bad input exits 2.

The curves are synthetic (afmfit.synthetic) and fitted for real (afmfit.fitting.fit_curve)
through an in-memory force table built from the first-order tension expansion (not
accurate, but a valid ForceTable: the report only needs the interface), so the tests
need neither the FEM nor the shipped table.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import write_synthetic_csv

from afmfit import reporting as rep
from afmfit.cli.report import report as report_cmd
from afmfit.curves import load_curves
from afmfit.fitting import fit_curve

pypdf = pytest.importorskip("pypdf")

R, E_TRUE, NU = 2e-6, 5e3, 0.5


@pytest.fixture(scope="module")
def table(toy_table):
    return toy_table


@pytest.fixture(scope="module")
def rows(table, tmp_path_factory):
    """Three fitted curves (t deduced twice, E once with Sneddon) and one that failed."""
    d = tmp_path_factory.mktemp("curves")
    out = []
    for j, t in enumerate((2e-3, 1e-2, 0.0)):
        path = write_synthetic_csv(d / f"c{j}.csv", lambda x, t=t: table.force(x, R, E_TRUE, t, NU),
                                   {"tip radius": R}, k=0.05, contact_m=1e-6,
                                   approach_range_m=0.8e-6, delta_max_m=0.45e-6, n_points=300,
                                   noise_N=20e-12, seed=j)
        curve = load_curves(path)[0]
        if t:
            res = fit_curve(curve, r=R, E=E_TRUE, solve_for=("t",), model=table.force,
                            model_name="table")
        else:
            res = fit_curve(curve, r=R)
        row = res.to_dict()
        row.update(file=str(path), curve=0, contact="frictionless", nu=NU,
                   table_path=table.path, table_hash=table.content_hash)
        out.append(row)
    bad = fit_curve((np.arange(4.0), np.zeros(4)), r=R, on_error="record", label="short.csv")
    assert bad.error
    row = bad.to_dict()
    row.update(file=str(d / "short.csv"), curve=0)
    out.insert(2, row)
    return out


@pytest.fixture(scope="module")
def written(rows, table, tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    info = rep.write_report(rows, d / "out.pdf", table=table, png_dir=d / "png", png_dpi=40,
                            progress=False)
    return info, d


def _text(pdf) -> list[str]:
    return [p.extract_text() or "" for p in pypdf.PdfReader(str(pdf)).pages]


def _not_blank(png) -> None:
    import matplotlib.image as mpimg

    img = mpimg.imread(str(png))[..., :3]
    ink = np.mean(np.min(img, axis=-1) < 0.8)
    assert img.std() > 0.02 and ink > 0.005, f"{png} looks blank (ink {ink:.4f})"


def test_page_count_and_plan(rows, written):
    info, d = written
    n = len(pypdf.PdfReader(str(d / "out.pdf")).pages)
    # summary + 3 fitted curves + the failed one's page + model + batch + the rows' appendix
    assert info["pages"] == ["summary:0", "curve:0", "curve:1", "curve:2", "curve:3", "model",
                             "batch", "row:0", "row:1", "row:2", "row:3"]
    assert n == len(info["pages"]) == len(rep.page_plan(rows))
    assert not list(d.glob(".out.pdf.*"))  # the temporary file was renamed


def test_summary_prints_the_fitted_values(rows, written, table):
    info, d = written
    summary = _text(d / "out.pdf")[0]
    assert "toy-first-order-table" in summary and table.content_hash in summary
    assert "measured accuracy" in summary and "0.001" in summary
    for row in rows:
        if row.get("error"):
            continue
        text = rep.param_text(row)
        assert text in summary, (text, summary)
        assert rep.format_value(row["b"]) in summary
        assert rep.format_value(row["hertz_E_Pa"], "Pa") in summary
    t_fit = rows[0]["t_N_per_m"]
    assert abs(t_fit / 2e-3 - 1) < 0.1  # the fit itself is sane
    assert f"{t_fit * 1e3:.4g} mN/m" in summary


def test_bad_curve_listed_with_reason(rows, written):
    info, d = written
    summary = _text(d / "out.pdf")[0]
    assert info["n_failed"] == 1
    assert "could not be fitted" in summary
    assert "short.csv" in summary and "FAILED" in summary
    assert "need at least 5" in summary  # the reason, from fit_curve


def test_curve_and_model_pages_have_their_panels(written):
    info, d = written
    pages = _text(d / "out.pdf")
    curve = pages[1]
    for panel in ("raw curve", "adhesion check", "force vs indentation", "log-log",
                  "residuals", "onset sensitivity", "apparent Hertz E", "table model"):
        assert panel in curve, panel
    assert "seed eq. 3" in pages[5] and "F / F_Hertz" in pages[5]
    # the failed curve's page: where it stopped and why (issue 10)
    assert "stopped at stage" in pages[3] and "need at least 5" in pages[3]
    assert "quality: good" in curve


def test_pages_render_to_png_not_blank(written):
    info, d = written
    assert len(info["png"]) == len(info["pages"])
    for png in info["png"]:
        _not_blank(png)
    if shutil.which("pdftoppm"):  # the PDF itself, where a rasteriser is available
        subprocess.run(["pdftoppm", "-png", "-r", "30", "-f", "1", "-l", "2",
                        str(d / "out.pdf"), str(d / "pp")], check=True)
        for png in sorted(d.glob("pp*.png")):
            _not_blank(png)


def test_cli_from_json_max_curves_and_missing_source(rows, table, tmp_path, monkeypatch):
    rows = [dict(r) for r in rows]
    rows[0]["file"] = str(tmp_path / "gone.csv")  # the source has disappeared
    res_json = tmp_path / "results.json"
    res_json.write_text(json.dumps(rows))
    monkeypatch.setattr("afmfit.reporting.writer.table_for", lambda rows, t: (table, None))
    out = tmp_path / "rep.pdf"
    r = CliRunner().invoke(report_cmd, [str(res_json), "--pdf", str(out), "--max-curves", "1",
                                        "--quiet"])
    assert r.exit_code == 0, r.output
    assert "5 pages" in r.output and "1 failed" in r.output
    pages = _text(out)
    assert len(pages) == 5  # summary, curve 0, model, batch, row 0
    assert "first 1 of 4 curves" in pages[0]
    assert "not found" in pages[1] and "drawing what the result row holds" in pages[1]


@pytest.mark.parametrize("content,needle", [
    (None, "no such file"),
    ("{not json", "not valid JSON"),
    ('[{"a": 1}]', "not afmfit fit results"),
    ('{"rows": []}', "expected the JSON list"),
    ("[]", "no result rows"),
])
def test_cli_bad_input_one_line_exit_2(tmp_path, content, needle):
    src = tmp_path / "x.json"
    if content is not None:
        src.write_text(content)
    r = CliRunner().invoke(report_cmd, [str(src), "--pdf", str(tmp_path / "o.pdf")])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("afmfit: error:") and needle in lines[0]
    assert not (tmp_path / "o.pdf").exists()


def test_cli_from_the_csv_of_fit_out(rows, table, tmp_path, monkeypatch):
    from afmfit.fitting.schema import write_csv

    csv_rows = tmp_path / "rows.csv"
    write_csv(rows, csv_rows)
    monkeypatch.setattr("afmfit.reporting.writer.table_for", lambda rows, t: (table, None))
    out = tmp_path / "rep.pdf"
    r = CliRunner().invoke(report_cmd, [str(csv_rows), "--pdf", str(out), "--max-curves", "0",
                                        "--quiet"])
    assert r.exit_code == 0, r.output
    assert "4 curves (1 failed" in r.output
    # the values read back from the CSV are the rows' (E = 5 kPa [..] on the summary)
    assert rep.param_text(rows[0]) in _text(out)[0].replace("\n", " ")


def test_cli_mixed_inputs_exit_2(tmp_path):
    r = CliRunner().invoke(report_cmd, ["a.json", "b.csv", "--pdf", str(tmp_path / "o.pdf")])
    assert r.exit_code == 2 and "not both" in r.output


MAP = Path(__file__).resolve().parent / "data" / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"


def test_force_map_page_from_the_files_grid(table, rows):
    """The map page places each row at its curve's grid index, read from the JPK map."""
    from afmfit.reporting.data import map_positions

    grid = [(c.metadata["grid index x"], c.metadata["grid index y"]) for c in load_curves(MAP)]
    assert len(set(grid)) == 4
    mrows = [{"file": str(MAP), "curve": i, "solved_for": ["E"], "E_Pa": 4e3 + 300 * i,
              "b": 1.45 + 0.01 * i, "r_m": R, "nu": NU, "error": None if i != 3 else "no contact"}
             for i in range(4)]
    positions = map_positions(mrows, None)
    assert positions == [tuple(map(float, g)) for g in grid]
    assert rep.page_plan(mrows, max_curves=0, positions=positions) == [
        "summary:0", "model", "batch", "map"]
    assert map_positions(rows, None) == [None] * len(rows)  # one curve per file: no map
    import matplotlib.pyplot as plt

    for name, fig in rep.report_figures(mrows, table=table, max_curves=0):
        if name == "map":
            img = fig.axes[0].get_images()[0].get_array()  # E in kPa, rows y, columns x
            xs, ys = sorted({g[0] for g in grid}), sorted({g[1] for g in grid})
            for i, (x, y) in enumerate(grid):
                got = img[ys.index(y), xs.index(x)]
                if i == 3:
                    assert np.ma.is_masked(got) or np.isnan(got)  # failed: white
                else:
                    assert got == pytest.approx(mrows[i]["E_Pa"] / 1e3, rel=1e-12)
        plt.close(fig)


def test_refit_files_through_batch(rows, tmp_path):
    try:
        from afmfit.batch import fit_paths  # noqa: F401
    except ImportError:
        pytest.skip("afmfit.batch.fit_paths is not available yet")
    src = Path(rows[3]["file"])  # the t = 0 curve: Sneddon, no table needed
    out = tmp_path / "refit.pdf"
    r = CliRunner().invoke(report_cmd, [str(src), "--pdf", str(out), "--r", str(R), "--t", "0",
                                        "--quiet"])
    assert r.exit_code == 0, r.output
    pages = _text(out)
    assert len(pages) == 4  # summary, the curve, model, its row
    assert "E = " in pages[0] and "c2.csv" in pages[0], pages[0]


def test_cli_module_imports_no_matplotlib():
    code = ("import sys, afmfit.cli.report, afmfit.reporting; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_pages_print_the_formatted_lines(rows, table):
    """Each page carries the lines `formatting` makes for it: the settings and one results
    line per curve on the summary, the values (or where it stopped) on each curve's page."""
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    from afmfit.reporting import formatting as fmt

    texts = {}
    for name, fig in rep.report_figures(rows, table=table):
        texts[name] = [t.get_text() for t in fig.findobj(Text)]
        plt.close(fig)
    summary = texts["summary:0"]
    for line in fmt.settings_lines(rows, table, None):
        assert line in summary, line
    for i, row in enumerate(rows):
        assert fmt.summary_line(i, row, table) in summary
        page = texts[f"curve:{i}"]
        if row.get("error"):
            lines = [text for text, _ in fmt.failure_lines(row)]
        else:
            lines = [fmt.headline(row), *fmt.value_lines(row, table)]
        for line in lines:
            assert line in page, (i, line)


def test_rows_written_by_afmfit_0_2_0_are_reported(tmp_path):
    """Rows of the 0.2.0 batch (benchmarks/results/rows_v0.2.0.json, its `<ROOT>` the checkout)
    of a JPK force map: the curves are reloaded from their files, the map page drawn from the
    file's grid, the onset read from `contact_method` (0.2.0 also wrote `onset_method`)."""
    import matplotlib.pyplot as plt

    from afmfit.reporting import formatting as fmt

    root = Path(__file__).resolve().parents[1]
    saved = json.loads((root / "benchmarks" / "results" / "rows_v0.2.0.json").read_text())
    old = json.loads(json.dumps(saved[f"tests/data/{MAP.name}|r"]).replace("<ROOT>", str(root)))
    assert all(r["afmfit_version"] == "0.2.0" and "onset_method" in r for r in old)
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    rows = rep.load_rows(path)
    names, notes = [], []
    for name, fig in rep.report_figures(rows, max_curves=1, base_dir=root):
        names.append(name)
        notes += [t.get_text() for t in fig.texts if "drawing what the result row" in
                  t.get_text()]
        plt.close(fig)
    assert names == ["summary:0", "curve:0", "model", "batch", "map", "row:0"]
    assert notes == []  # curve 0 reloaded from its file
    assert any(ln.startswith("onset: fit ") for ln in fmt.settings_lines(rows, None, "x"))


def test_a_report_of_nothing_but_failures_exits_non_zero(tmp_path):
    """``afmfit report FILE --pdf`` where every curve fails (no tip radius) wrote the PDF and
    exited 0; it exits 2 as ``afmfit fit`` does (the curve failed on its settings), naming
    why, and still writes the PDF that lists it. An unwritable PDF names the path asked for,
    not the atomic write's temporary file."""
    spot = Path(__file__).parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
    out = tmp_path / "r.pdf"
    r = CliRunner().invoke(report_cmd, [str(spot), "--pdf", str(out), "--quiet"])
    assert r.exit_code == 2 and out.exists()
    assert "1 curve (1 failed" in r.output and "nothing could be fitted" in r.output
    assert "needs the tip radius" in r.output
    locked = Path("/sys/afmfit_r.pdf")  # sysfs refuses new files, even to root
    if not locked.parent.is_dir():
        pytest.skip("no /sys here to refuse a file")
    r = CliRunner().invoke(report_cmd, [str(spot), "--r", "10e-6", "--t", "0", "--pdf",
                                        str(locked), "--quiet"])
    assert r.exit_code == 2 and f"cannot write {locked}:" in r.output, r.output
    assert ".tmp" not in r.output


def test_the_report_shows_t_and_says_what_it_leaves_out(tmp_path):
    """Real and sample curves: the summary table had no t (only the first deduced
    parameter), a t bound read "t = -" on the curve pages and a given t looked fitted; the
    summary's and the curve pages' warnings were cut off unsaid. Now every row's t is in the
    table (value [interval], bound, or given), and each page shows a warning whole or counts
    it among those left out."""
    from matplotlib.text import Text

    from afmfit import batch
    from afmfit.reporting import formatting as fmt

    root = Path(__file__).resolve().parents[1]
    rows = (batch.fit_paths([str(root / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"),
                             str(root / "tests" / "data" / "fmt-igor-fd_U3_3_p10004.ibw")],
                            r=10e-6, progress=False)
            + batch.fit_paths([str(root / "sample_curves" / "pdms_sharp_tip.csv")], r=50e-9,
                              t=4.333e-3, progress=False))
    texts = {}
    import matplotlib.pyplot as plt

    for name, fig in rep.report_figures(rows):
        texts[name] = [t.get_text() for t in fig.findobj(Text)]
        plt.close(fig)
    kinds = [fmt.parameter_text(r, "t") for r in rows]
    assert kinds[0].startswith("t < ") and kinds[0].endswith("(bound)")  # spot3: not determined
    assert kinds[1].startswith("t = ") and "[" in kinds[1]               # Igor: determined
    assert kinds[2] == "t = 4.333 mN/m (given)"                          # PDMS: given
    summary = "\n".join(texts["summary:0"])
    for i, r in enumerate(rows):
        assert kinds[i] in summary
        page = texts[f"curve:{i}"]
        assert kinds[i] in page
        n_warn = len(r["warnings"])
        shown = sum(1 for t in page if t.startswith("! "))
        more = [t for t in page if t.startswith("+ ") and "more warnings" in t]
        left = int(more[0].split()[1]) if more else 0
        assert shown + left == n_warn, (i, shown, left, n_warn)


def test_the_map_page_names_its_file_grid_indices_and_curves():
    """The 2x2 map (real; its curves at grid indices 0 and 9): the page's axes ran from
    -0.5 to 1.5 in quarters (image pixels), its title named no file, and its cells no
    curve. Now the ticks are the file's grid indices, the title its name, and each cell
    the curve's number, starred when the fit is poor."""
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    from afmfit import batch

    fmap = Path(__file__).parent / "data" / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
    rows = batch.fit_paths([str(fmap)], r=10e-6, t=0.0, progress=False)
    figs = dict(rep.report_figures(rows))
    fig = figs["map"]
    texts = [t.get_text() for t in fig.findobj(Text)]
    assert "force map: fmt-jpk-fd_map2x2_extracted.jpk-force-map" in texts
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "9"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0", "9"]
    for i, r in enumerate(rows):
        assert f"{i}{'*' if r['quality'] == 'poor' else ''}" in texts
    for f in figs.values():
        plt.close(f)


def test_the_batch_page_shows_t_and_what_kind_of_E_it_mixes():
    """The batch page had E and b only, no t, and mixed joint E-t fits with E at t = 0
    (t not determined) unsaid. Real curves, r only: a t histogram over the curves that
    determine t, and a line counting the bounds, the E at t = 0 and the poor fits, from
    the rows."""
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    from afmfit import batch

    data = Path(__file__).parent / "data"
    rows = batch.fit_paths([str(data / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"),
                            str(data / "fmt-igor-fd_U3_3_p10004.ibw")], r=10e-6,
                           progress=False)
    figs = dict(rep.report_figures(rows))
    texts = [t.get_text() for t in figs["batch"].findobj(Text)]
    n_t = sum(r["t_N_per_m"] is not None for r in rows)
    n_bound = sum((r["bound"] or {}).get("parameter") == "t" for r in rows)
    n_poor = sum(r["quality"] == "poor" for r in rows)
    assert n_t >= 1 and n_bound >= 1
    assert any(t.startswith(f"t: n = {n_t}, median ") for t in texts)
    assert (f"{len(rows)} fitted curves ({n_poor} poor), 0 failed; t given only a bound on "
            f"{n_bound}, and their E is at t = 0 on {n_bound}") in texts
    for f in figs.values():
        plt.close(f)


def test_the_model_page_counts_the_curves_it_leaves_out():
    """spot3 (t not determined: no τ) and the Igor curve (τ fitted): the model page drew
    one red point and said nothing of the other; it now counts both."""
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    from afmfit import batch

    data = Path(__file__).parent / "data"
    rows = batch.fit_paths([str(data / "fmt-jpk-fd_spot3-0192.jpk-force"),
                            str(data / "fmt-igor-fd_U3_3_p10004.ibw")], r=10e-6,
                           progress=False)
    assert rows[0]["tau"] is None and rows[1]["tau"] > 0
    figs = dict(rep.report_figures(rows))
    texts = [t.get_text() for t in figs["model"].findobj(Text)]
    assert any(t.startswith("this batch: 1 of 2 curves drawn;\n1 without a τ") for t in texts)
    for f in figs.values():
        plt.close(f)


def test_a_bound_not_found_and_a_given_value_are_not_shown_as_results():
    """A t bound without a value printed "t < - (bound)"; the batch histogram of E counted
    the E given to rows that deduced r."""
    from afmfit.reporting import batch_pages
    from afmfit.reporting import formatting as fmt

    row = {"solved_for": ["E"], "E_Pa": 5e3, "t_N_per_m": None,
           "bound": {"parameter": "t", "side": "upper", "value": None}}
    assert fmt.parameter_text(row, "t") == "t: no upper bound found"
    rows = [{"solved_for": ["E"], "E_Pa": 5e3, "b": 1.4},
            {"solved_for": ["E"], "E_Pa": 7e3, "b": 1.3},
            {"solved_for": ["r"], "E_Pa": 500.0, "r_m": 2e-6, "b": 1.2}]
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    fig = batch_pages.batch_page(rows)
    texts = [t.get_text() for t in fig.findobj(Text)]
    plt.close(fig)
    assert any(t.startswith("E: n = 2, median 6 kPa") for t in texts), texts


def test_the_summary_counts_the_warnings_it_has_no_room_for():
    """More warnings than a summary page holds were cut off unsaid: the page shows some and
    says how many more there are, on which curves; shown and counted make the whole."""
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    from afmfit.reporting.summary import summary_pages

    rows = [{"file": f"c{i}.csv", "curve": 0, "solved_for": ["E"], "E_Pa": 5e3,
             "warnings": [f"warning {i}.{k}" for k in range(12)]} for i in range(10)]
    (name, fig), = list(summary_pages(rows, None, "no table", None))
    texts = [t.get_text() for t in fig.findobj(Text)]
    plt.close(fig)
    shown = sum(1 for t in texts if t.split(": ", 1)[-1].startswith("warning "))
    (more,) = [t for t in texts if t.startswith("... ") and "more warnings" in t]
    left = int(more.split()[1])
    assert 0 < shown < 120 and shown + left == 120
