"""`afmfit fit` end to end: JSON keys, CSV output, exit codes, error rows, real files.

The command is exercised through a local click group.
Table-model runs use the default table, or $AFMFIT_TABLE, or /tmp/tab1.h5; they are skipped
when none exists. Real-file runs use --t 0 (Sneddon), which needs no table.
"""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from afmfit.batch import STABLE_KEYS, parse_range
from afmfit.cli.fit import BLOCK_MAX, fit
from afmfit.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
SAMPLES = ROOT / "sample_curves"
PDMS = SAMPLES / "pdms_sharp_tip.csv"  # r = 50 nm, E = 130 kPa, t = 4.333 mN/m (tau = 0.5)


def _table_env():
    from afmfit.forcetable import default_table_path

    if os.environ.get("AFMFIT_TABLE") and Path(os.environ["AFMFIT_TABLE"]).exists():
        return {}
    if default_table_path().exists():
        return {}
    if Path("/tmp/tab1.h5").exists():
        return {"AFMFIT_TABLE": "/tmp/tab1.h5"}
    return None


TABLE_ENV = _table_env()
needs_table = pytest.mark.skipif(TABLE_ENV is None, reason="no force table available")


@click.group()
def cli():
    pass


cli.add_command(fit)


def run(*args, env=None):
    runner = CliRunner()
    return runner.invoke(cli, ["fit", "--quiet", *map(str, args)], env=env or TABLE_ENV or {})


def one_line_error(res):
    """The run failed with exactly one line on stderr (what, where, how to fix), no
    traceback."""
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("afmfit: error: "), lines
    assert not res.stdout.strip(), res.stdout  # not said a second time on stdout


@needs_table
def test_json_has_the_stable_keys_and_recovers_E():
    res = run(PDMS, "--r", "50e-9", "--t", "4.333e-3", "--json")
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert isinstance(rows, list) and len(rows) == 1
    row = rows[0]
    for k in STABLE_KEYS:
        assert k in row
    assert row["error"] is None
    assert row["solved_for"] == ["E"]
    assert abs(row["E_Pa"] / 130e3 - 1) < 0.05
    lo, hi = row["interval_E_Pa"]
    assert lo < row["E_Pa"] < hi
    # settings and report material
    for k in ("contact_method", "contact_point_m", "model", "nu", "contact", "table_path",
              "table_hash", "afmfit_version", "source_path", "preprocessing", "rms_N", "r2",
              "warnings"):
        assert k in row
    assert row["table_hash"]
    assert len(row["onset_sensitivity"]["value"]) == len(row["onset_sensitivity"]["shift_m"])
    assert len(row["apparent_E"]["E_app_Pa"]) > 3


@needs_table
def test_csv_out_and_readable_summary(tmp_path):
    out = tmp_path / "results.csv"
    res = run(PDMS, "--r", "50e-9", "--t", "4.333e-3", "--out", out)
    assert res.exit_code == 0, res.output
    assert "E = " in res.stdout and "kPa" in res.stdout
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 1
    assert abs(float(rows[0]["E_Pa"]) / 130e3 - 1) < 0.05
    assert rows[0]["error"] == ""
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@needs_table
def test_one_bad_file_gives_an_error_row_and_exit_1(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("this is, not a curve\n1,2\n")
    res = run(PDMS, bad, "--r", "50e-9", "--t", "4.333e-3", "--json")
    assert res.exit_code == 1
    rows = json.loads(res.stdout)
    assert len(rows) == 2
    good = [r for r in rows if r["error"] is None]
    errs = [r for r in rows if r["error"]]
    assert len(good) == 1 and len(errs) == 1
    assert errs[0]["file"].endswith("bad.csv")
    assert errs[0]["E_Pa"] is None
    assert good[0]["E_Pa"] > 0


def test_nothing_readable_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("garbage\n")
    res = run(bad, "--r", "1e-6", "--t", "0")
    assert res.exit_code == 2
    one_line_error(res)
    assert "afmfit: error:" in res.stderr
    res = run(tmp_path / "missing.csv", "--r", "1e-6", "--t", "0")
    assert res.exit_code == 2 and "no such file" in res.stderr


def test_a_real_file_that_cannot_be_read_is_said_once(tmp_path):
    # a user's first run, without --quiet: the closing line alone; two such files: a line
    # each (the file named once in it) and the closing line
    jpk = DATA / "fmt-jpk-fd_single-modified_2023.jpk-force"  # records no spring constant
    res = CliRunner().invoke(cli, ["fit", str(jpk), "--r", "10e-6"])
    assert res.exit_code == 2
    one_line_error(res)
    assert str(jpk) in res.stderr and "--k" in res.stderr
    csv_k = DATA / "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv"  # no spring constant
    res = CliRunner().invoke(cli, ["fit", str(jpk), str(csv_k), "--r", "10e-6"])
    assert res.exit_code == 2
    lines = res.stdout.splitlines()
    assert [ln.split(": ERROR ")[0] for ln in lines] == [str(jpk), str(csv_k)]
    for ln, path in zip(lines, (jpk, csv_k), strict=True):
        assert ln.count(path.name) == 1 and "--k" in ln, ln
    assert res.stderr.count("afmfit: error: nothing could be fitted") == 1


def test_quiet_batch_names_the_first_failure_and_where_the_others_are(tmp_path):
    # a batch (more than BLOCK_MAX curves) with --quiet prints no rows, so the closing line
    # says why the first curve failed and where each curve's reason is (the rows, or --out's
    # error column); with the rows printed it points to them
    jpk = DATA / "fmt-jpk-fd_single-modified_2023.jpk-force"  # records no spring constant
    spot3 = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
    files = [jpk] + [spot3] * BLOCK_MAX
    n = len(files)
    for extra, where in (((), "without --quiet"), (("--out", tmp_path / "rows.csv"), "rows.csv")):
        res = run(*files, "--r", "10e-6", "--t", "0", "--no-sensitivity", *extra)
        assert res.exit_code == 1
        assert "ERROR" not in res.stdout
        last = res.stderr.strip().splitlines()[-1]
        assert last.startswith(f"afmfit: 1 of {n} curves failed, the first: ") and "--k" in last
        assert where in last, last
    res = run(jpk, spot3, "--r", "10e-6", "--t", "0", "--no-sensitivity")  # blocks printed
    assert res.exit_code == 1 and "ERROR" in res.stdout
    assert res.stderr.strip().splitlines()[-1] == "afmfit: 1 of 2 curves failed (see their rows)"


def test_missing_spring_constant_names_the_option(tmp_path):
    f = tmp_path / "hf.csv"
    f.write_text("height (nm), force (nN)\n" + "".join(
        f"{100 - i}, {max(0.0, (50 - (100 - i)) * 0.01):.4f}\n" for i in range(100)))
    res = run(f, "--r", "1e-6", "--t", "0")
    assert res.exit_code == 2
    one_line_error(res)
    assert "--k" in res.stderr and "spring constant" in res.stderr


def test_missing_radius_names_the_option(tmp_path):
    f = tmp_path / "ind.csv"
    f.write_text("indentation (nm), force (nN)\n" + "".join(
        f"{d}, {0.001 * max(d, 0) ** 1.5:.6f}\n" for d in range(-50, 100)))
    res = run(f, "--t", "0")
    assert res.exit_code == 2
    one_line_error(res)
    assert "--r" in res.stderr and "tip radius" in res.stderr


def test_a_header_radius_without_unit_is_refused_with_the_fix(tmp_path):
    """'# tip radius: 5' is read as 5 m (SI): refused for that curve with how to mend it; the
    same header with its unit (5 um) fits, and finds r = 5e-6 m."""
    body = "indentation (nm), force (nN)\n" + "".join(
        f"{d}, {0.001 * max(d, 0) ** 1.5:.6f}\n" for d in range(-50, 100))
    bad, good = tmp_path / "bad.csv", tmp_path / "good.csv"
    bad.write_text("# tip radius: 5\n" + body)
    good.write_text("# tip radius: 5 um\n" + body)
    res = run(bad, "--t", "0")
    assert res.exit_code == 2
    one_line_error(res)
    assert "tip radius 5 m" in res.stderr and "5 um" in res.stderr
    res = run(good, "--t", "0", "--json", env={})
    assert res.exit_code == 0 and json.loads(res.stdout)[0]["r_m"] == pytest.approx(5e-6)
    # solving for r, the header's 5 m is only a start: not used, said, and r still found
    E = json.loads(res.stdout)[0]["E_Pa"]
    res = run(bad, "--E", repr(E), "--t", "0", "--json", env={})
    row = json.loads(res.stdout)[0]
    assert res.exit_code == 0 and row["r_m"] == pytest.approx(5e-6, rel=1e-3)
    assert any("tip radius 5 m" in w and "not used as the start" in w for w in row["warnings"])


def test_a_given_t_above_any_soft_solids_gets_a_unit_hint():
    """--t 4.333 (meant as mN/m) is within the fits' 10 N/m, so it is fitted, but the row
    says it is 60 times water's surface tension and how to give 4.333 mN/m."""
    res = run(DATA / "fmt-jpk-fd_spot3-0192.jpk-force", "--r", "10e-6", "--t", "4.333",
              "--json", env={})
    (row,) = json.loads(res.stdout)
    assert any("meant in mN/m" in w and "--t 4.333e-3" in w for w in row["warnings"])
    res = run(DATA / "fmt-jpk-fd_spot3-0192.jpk-force", "--r", "10e-6", "--t", "4.333e-3",
              "--json", env={})
    assert not any("meant in mN/m" in w for w in json.loads(res.stdout)[0]["warnings"])


@pytest.mark.parametrize("args, word", [
    (["--r", "1e-6", "--E", "1e3", "--t", "0.01"], "nothing to solve"),
    (["--r", "1e-6", "--t", "0", "--range", "0:12"], "unit"),
    (["--r", "1e-6", "--t", "0", "--range", "12nm:5nm"], "lower end"),
    (["--r", "-1", "--t", "0"], "--r"),
    (["--r", "1e-6", "--t", "0", "--jobs", "0"], "--jobs"),
    (["--r", "1e-6", "--t", "0", "--jobs", "two"], "--jobs"),
    # values in another unit than SI: 10 µm typed as 10, 30 mN/m as 30, 130 kPa as 130e12
    (["--r", "10", "--t", "0"], "--r 10 m is not an AFM tip radius"),
    (["--r", "10e-6", "--t", "30"], "--t 30 N/m is not a surface tension"),
    (["--r", "10e-6", "--E", "130e12"], "--E 1.3e+14 Pa is not a Young's modulus"),
    # a spring constant in N/m whatever the file: refused once, not in every file's row
    (["--r", "10e-6", "--t", "0", "--k", "1e5"], "--k: the spring constant 100000 N/m"),
])
def test_bad_usage_exits_2(args, word):
    res = run(DATA / "fmt-jpk-fd_spot3-0192.jpk-force", *args)
    assert res.exit_code == 2, res.output
    one_line_error(res)
    assert word in res.stderr


def test_parse_range():
    assert parse_range("0:12nm") == pytest.approx((0.0, "m", 12e-9, "m"))
    assert parse_range("0:0.25r") == (0.0, "m", 0.25, "r")
    assert parse_range("0 : 1.5 um") == pytest.approx((0.0, "m", 1.5e-6, "m"))
    assert parse_range("2nm:0.25r") == pytest.approx((2e-9, "m", 0.25, "r"))
    assert parse_range(None) is None
    for bad in ("12nm", "0:12", "0:-1nm", "a:b", "0:0nm", "5nm:2nm", "-1nm:5nm"):
        with pytest.raises(InputError):
            parse_range(bad)


@needs_table
def test_range_lower_end_leaves_shallow_points_out():
    """--range 3nm:0.3r: fewer points, the same E within its interval, and the window in
    the row; the lower end above the upper one is one clear error."""
    args = (PDMS, "--r", "50e-9", "--t", "4.333e-3", "--json", "--no-sensitivity")
    full = json.loads(run(*args, "--range", "0:0.3r").stdout)[0]
    cut = json.loads(run(*args, "--range", "3nm:0.3r").stdout)[0]
    assert cut["error"] is None and cut["fit_delta_min_m"] == pytest.approx(3e-9)
    assert full["fit_delta_min_m"] is None
    # the contact points with 0 < delta < 3 nm are gone (about 3/15 of the contact part)
    assert 0 < full["n_points"] - cut["n_points"] < 0.5 * full["n_points"]
    lo, hi = cut["interval_E_Pa"]
    assert lo < full["E_Pa"] < hi
    res = run(*args, "--range", "20nm:0.3r")
    assert res.exit_code == 1 and "not below the upper end" in res.stdout


@pytest.mark.parametrize("name, n", [
    ("fmt-jpk-fd_spot3-0192.jpk-force", 1),
    ("fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force", 1),
    ("fmt-jpk-fd_map2x2_extracted.jpk-force-map", 4),
])
def test_real_jpk_files_give_plausible_hertz_E(name, n):
    res = run(DATA / name, "--r", "5e-6", "--t", "0", "--json", env={})
    assert res.exit_code in (0, 1), res.output
    rows = json.loads(res.stdout)
    assert len(rows) == n
    fitted = [r for r in rows if r["error"] is None]
    assert fitted, rows[0]["error"]
    for r in fitted:
        assert 1.0 < r["hertz_E_Pa"] < 1e8
        assert 0.8 < r["sneddon_E_Pa"] / r["hertz_E_Pa"] < 1.25


def test_folder_and_glob_input_expand(tmp_path):
    import shutil

    shutil.copy(DATA / "fmt-jpk-fd_spot3-0192.jpk-force", tmp_path / "a.jpk-force")
    shutil.copy(DATA / "LICENSE.afmformats", tmp_path / "LICENSE.afmformats")  # skipped
    res = run(tmp_path, "--r", "5e-6", "--t", "0", "--json", env={})
    rows = json.loads(res.stdout)
    assert res.exit_code == 0 and len(rows) == 1
    res = run(str(tmp_path / "*.jpk-force"), "--r", "5e-6", "--t", "0", "--json", env={})
    assert res.exit_code == 0 and len(json.loads(res.stdout)) == 1


def test_jobs_2_gives_the_same_rows():
    f = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
    args = (f, f, f, "--r", "5e-6", "--t", "0", "--json")
    a = json.loads(run(*args, env={}).stdout)
    b = json.loads(run(*args, "--jobs", "2", env={}).stdout)
    assert len(a) == 3
    assert [r["E_Pa"] for r in a] == pytest.approx([r["E_Pa"] for r in b], rel=1e-9)


def test_auto_jobs_gives_each_worker_enough_curves(monkeypatch):
    """--jobs auto: one worker per available CPU as long as each gets MIN_UNITS_PER_JOB
    files or curves (benchmarks/jobs_default.py: from 2 × 16 curves on two workers are no
    slower than one); fewer: this process. The --help text states the same number."""
    from afmfit import parallel

    m = parallel.MIN_UNITS_PER_JOB
    monkeypatch.setattr(parallel, "available_cpus", lambda: 2)
    assert [parallel.auto_jobs(n) for n in (0, 1, 2 * m - 1, 2 * m, 1000)] == [1, 1, 1, 2, 2]
    monkeypatch.setattr(parallel, "available_cpus", lambda: 1)
    assert parallel.auto_jobs(1000) == 1
    help_text = " ".join(CliRunner().invoke(cli, ["fit", "--help"]).output.split())
    assert f"has at least {m} files or curves per worker" in help_text
    for bad in (0, -1, 1.5, "two", True):
        with pytest.raises(InputError):
            parallel.check_jobs(bad)


def test_available_cpus_honours_a_cgroup_quota(tmp_path, monkeypatch):
    """A container's CPU quota (cgroup v2 cpu.max: quota and period in µs) caps the workers
    of --jobs auto below the CPUs the affinity mask shows; 'max' is no quota."""
    from afmfit import parallel

    f = tmp_path / "cpu.max"
    for text, want in (("max 100000\n", None), ("150000 100000\n", 1.5),
                       ("400000 100000\n", 4.0), ("garbage\n", None)):
        f.write_text(text)
        assert parallel._cgroup_cpu_quota(str(f)) == want
    assert parallel._cgroup_cpu_quota(str(tmp_path / "absent")) is None
    monkeypatch.setattr(parallel, "_cgroup_cpu_quota", lambda: 1.5)
    assert parallel.available_cpus() == 1


def test_auto_jobs_on_real_files_same_rows_and_no_pool_for_few(tmp_path, monkeypatch):
    """The CLI's default (--jobs auto) on 2·MIN_UNITS_PER_JOB copies of the spot3 JPK curve
    starts two workers (two CPUs) and gives the rows of --jobs 1 bit for bit; a batch
    of fewer curves is fitted in this process (no pool started)."""
    import concurrent.futures

    from afmfit import parallel

    monkeypatch.setattr(parallel, "available_cpus", lambda: 2)
    started = []
    real_pool = concurrent.futures.ProcessPoolExecutor

    def pool(*args, **kw):
        started.append(kw.get("max_workers"))
        return real_pool(*args, **kw)

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", pool)
    n = 2 * parallel.MIN_UNITS_PER_JOB
    for i in range(n):
        shutil.copy(DATA / "fmt-jpk-fd_spot3-0192.jpk-force", tmp_path / f"s{i:02d}.jpk-force")
    args = ("--r", "10e-6", "--t", "0", "--json")
    auto = run(tmp_path, *args, env={})
    assert started == [2], started
    one = run(tmp_path, *args, "--jobs", "1", env={})
    assert auto.exit_code == one.exit_code == 0
    assert auto.stdout == one.stdout and len(json.loads(one.stdout)) == n
    started.clear()
    few = sorted(tmp_path.iterdir())[: n - 1]
    assert run(*few, *args, env={}).exit_code == 0 and started == []


def test_auto_jobs_counts_curves_not_files(tmp_path, monkeypatch):
    """What --jobs auto decides, on a machine of 2 or 64 CPUs (the pool itself stubbed out):
    a folder of force maps uses every CPU, whether it has few maps (their curves shared out)
    or many (whole files, the first map's curve count times the files); a folder of single
    curves one worker per MIN_UNITS_PER_JOB of them; loaded curves never go as whole files
    (with a journal they once crashed: a curve is no journal key)."""
    import os

    from afmfit import batch, load, parallel
    from afmfit.curves.jpk_maps import repeat_map

    decided = []
    monkeypatch.setattr(batch, "_run", lambda slots, tasks, settings, jrn, by_file, par, jobs,
                        client, progress: decided.append((by_file, jobs)) or iter(()))
    fmap = repeat_map(DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
                      tmp_path / "m.jpk-force-map", 40)
    maps, singles = tmp_path / "maps", tmp_path / "singles"
    maps.mkdir()
    singles.mkdir()
    for i in range(300):
        if i < 32:
            os.link(fmap, maps / f"m{i:03d}.jpk-force-map")
        os.link(DATA / "fmt-jpk-fd_spot3-0192.jpk-force", singles / f"s{i:03d}.jpk-force")
    m = parallel.MIN_UNITS_PER_JOB
    spot3 = sorted(singles.iterdir())
    cases = [(64, [maps], (False, 64)),                        # 32 maps: curves shared out
             (64, [*[maps] * 8], (True, 64)),                  # 256 maps: whole files
             (64, [singles], (True, 300 // m)),                 # 300 single curves
             (2, spot3[:40], (True, 2)),
             (2, spot3[:2 * m - 1], (False, 1)),
             (2, [fmap], (False, 2))]                           # one map's 40 curves
    for cpus, paths, want in cases:
        monkeypatch.setattr(parallel, "available_cpus", lambda cpus=cpus: cpus)
        decided.clear()
        list(batch.iter_fit_paths([str(p) for p in paths], r=10e-6, t=0.0, jobs="auto",
                                  progress=False))
        assert decided == [want], (cpus, len(paths), decided)
    curves = [c for p in spot3[:40] for c in load(p)]
    decided.clear()
    list(batch.iter_fit_paths(curves, r=10e-6, t=0.0, jobs="auto", progress=False,
                              journal=tmp_path / "j.journal"))
    assert decided == [(False, 2)]


@needs_table
def test_many_files_parallel_by_file_keep_order_and_error_rows(tmp_path):
    """With >= 4 files per job each worker loads and fits whole files: the rows come back in
    the order of the paths, equal to the serial ones, and a bad file stays one error row."""
    for i in range(9):
        shutil.copy(PDMS, tmp_path / f"c{i}.csv")
    (tmp_path / "c4.csv").write_text("not a force curve\n1,2\n")
    args = (tmp_path, "--r", "50e-9", "--t", "4.333e-3", "--json")
    a = run(*args)
    b = run(*args, "--jobs", "2")
    assert a.exit_code == b.exit_code == 1
    ra, rb = json.loads(a.stdout), json.loads(b.stdout)
    assert [Path(r["file"]).name for r in rb] == [f"c{i}.csv" for i in range(9)]
    assert [r["error"] is None for r in rb] == [i != 4 for i in range(9)]
    assert [r["E_Pa"] for r in ra] == [r["E_Pa"] for r in rb]


def test_fit_cli_imports_light():
    code = ("import afmfit.cli.fit, sys; bad = [m for m in ('numpy', 'scipy', 'skfem', "
            "'matplotlib', 'h5py') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


@needs_table
def test_no_sensitivity_skips_only_the_onset_refits():
    args = (PDMS, "--r", "50e-9", "--t", "4.333e-3", "--json")
    on = json.loads(run(*args).stdout)[0]
    off = json.loads(run(*args, "--no-sensitivity").stdout)[0]
    assert len(on["onset_sensitivity"]["value"]) == 7 and not off["onset_sensitivity"]
    assert off["settings"]["sensitivity"] is False and on["settings"]["sensitivity"] is True
    assert off["E_Pa"] == on["E_Pa"] and off["interval_E_Pa"] == on["interval_E_Pa"]


def test_an_unexpected_error_in_one_curve_is_an_error_row(tmp_path, monkeypatch):
    """A bug hit by one curve (here a TypeError) costs only that curve its result."""
    from afmfit import batch
    from afmfit.fitting import pipeline

    for i in range(3):
        shutil.copy(PDMS, tmp_path / f"c{i}.csv")
    real = pipeline.fit_curve

    def flaky(data, **kw):
        if kw.get("label", "").startswith("c1"):
            raise TypeError("boom")
        return real(data, **kw)

    monkeypatch.setattr(pipeline, "fit_curve", flaky)
    rows = batch.fit_paths([str(tmp_path)], r=50e-9, t=0.0, progress=False)
    assert [r["error"] is None for r in rows] == [True, False, True]
    # the message, never the exception's type name (issue 10)
    assert "internal error" in rows[1]["error"] and "boom" in rows[1]["error"]
    assert "TypeError" not in rows[1]["error"]
