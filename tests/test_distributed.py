"""Fitting on a real Dask LocalCluster (2 worker processes) and batches that survive interruption:
the same rows as one local process, a lost worker loses no row, a file that kills its worker twice
becomes its error row, and a killed client resumes to the same final file."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from click.testing import CliRunner

import afmfit
from afmfit.batch import fit_paths
from afmfit.cli import main
from afmfit.journal import Journal

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = sorted(str(p) for p in (ROOT / "sample_curves").glob("*.csv"))
DATA = sorted(str(p) for p in (ROOT / "tests" / "data").iterdir()
              if not p.name.startswith("LICENSE"))
SPOT3 = ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
PDMS = ROOT / "sample_curves" / "pdms_sharp_tip.csv"
#: seconds to wait for the nannies to restart killed workers (a fresh process importing Dask:
#: a few seconds idle, over a minute on a 2-core machine running several test suites)
WORKERS_BACK_S = 240


@pytest.fixture(scope="module")
def client():
    from afmfit.dask_client import dask_client

    with dask_client("local:2") as c:
        yield c


def test_local_cluster_settings_hold_while_it_runs(client):
    """The LocalCluster reads some settings when things happen, long after it started: a lost
    worker's nanny is closed after lost-worker-timeout (Dask's 15 s would close a nanny that
    is still restarting its worker on a loaded machine, and the batch could be left with no
    worker at all)."""
    import dask

    from afmfit.dask_client import LOCAL_CONFIG

    assert {k: dask.config.get(k) for k in LOCAL_CONFIG} == LOCAL_CONFIG


def test_dask_rows_equal_local_rows(client):
    """Sample curves (their header r) and the real files (r = 10 µm, t = 0): identical rows."""
    for paths, kw in ((SAMPLES, {"sensitivity": False}),
                      (DATA, {"r": 10e-6, "t": 0.0, "sensitivity": False})):
        local = fit_paths(paths, progress=False, **kw)
        remote = fit_paths(paths, progress=False, client=client, **kw)
        assert len(remote) == len(local) > len(paths) - 1
        assert json.dumps(remote) == json.dumps(local)


def _copies(tmp_path, src, n):
    folder = tmp_path / "batch"
    folder.mkdir()
    for i in range(n):
        shutil.copy(src, folder / f"c{i:03d}{src.suffix}")
    return sorted(str(p) for p in folder.iterdir())


def test_a_worker_lost_mid_batch_loses_no_row(client, tmp_path, monkeypatch):
    """The worker fitting one chunk is killed (SIGKILL) the first time: Dask retries it."""
    import cloudpickle

    import afmfit.distributed as D

    paths = _copies(tmp_path, PDMS, 12)
    marker = tmp_path / "killed-once"
    victim = paths[5]
    cloudpickle.register_pickle_by_value(sys.modules[__name__])

    def work(chunk, settings):
        if victim in chunk and not marker.exists():
            marker.write_text("x")
            os.kill(os.getpid(), signal.SIGKILL)
        return D._fit_files(chunk, settings)

    monkeypatch.setattr(D, "WORK", work)
    rows = fit_paths(paths, sensitivity=False, progress=False, client=client)
    assert marker.exists(), "the worker was not killed: the test did not test anything"
    local = fit_paths(paths, sensitivity=False, progress=False)
    assert json.dumps(rows) == json.dumps(local)
    client.wait_for_workers(2, timeout=WORKERS_BACK_S)


@contextmanager
def _no_queuing(client):
    """Every task sent to a worker when it is submitted (the scheduler queues none): all the
    tasks of a worker that dies were on it, and each counts that death."""
    def set_saturation(value, dask_scheduler=None):
        old, dask_scheduler.WORKER_SATURATION = dask_scheduler.WORKER_SATURATION, value
        return old

    old = client.run_on_scheduler(set_saturation, math.inf)
    try:
        yield
    finally:
        client.run_on_scheduler(set_saturation, old)


def test_a_file_that_kills_its_worker_twice_is_its_error_row(client, tmp_path, monkeypatch):
    """Only the poisoned file is an error row, although the files queued behind it failed with
    it: with every task on its worker from the start, the poison (the first file, run first)
    kills worker A, A's other files move to worker B behind it and fail when it kills B too
    (two deaths each: KilledWorker). They ran alone afterwards (checked), the poison too."""
    import cloudpickle

    import afmfit.distributed as D

    paths = _copies(tmp_path, PDMS, 8)  # 2 workers: 8 chunks of one file
    poison = paths[0]
    ran = tmp_path / "ran"
    ran.mkdir()
    cloudpickle.register_pickle_by_value(sys.modules[__name__])

    def work(chunk, settings):
        from distributed import get_worker

        (ran / get_worker().get_current_task()).touch()
        if poison in chunk:
            os.kill(os.getpid(), signal.SIGKILL)
        return D._fit_files(chunk, settings)

    monkeypatch.setattr(D, "WORK", work)
    with _no_queuing(client):
        rows = fit_paths(paths, sensitivity=False, progress=False, client=client)
    assert [r["file"] for r in rows] == paths
    bad = [r for r in rows if r["error"]]
    assert [r["file"] for r in bad] == [poison]
    assert "died each time" in bad[0]["error"]
    good = [r for r in rows if not r["error"]]
    assert len({r["E_Pa"] for r in good}) == 1  # the same curve seven times, the same answer
    alone = {int(k.name.rsplit("-", 1)[1]) for k in ran.iterdir() if "-alone-" in k.name}
    assert 0 in alone and len(alone) > 1, f"no healthy file failed with the poison: {alone}"
    client.wait_for_workers(2, timeout=WORKERS_BACK_S)


def test_work_the_cluster_cancels_stops_the_batch_without_error_rows(client, tmp_path,
                                                                     monkeypatch):
    """Cancelled chunks (what a lost scheduler connection does to every future) are not the
    files' fault: no error row (it would be journaled and never refitted), one clear error."""
    import cloudpickle

    import afmfit.distributed as D
    from afmfit.fitting import FitSettings

    paths = _copies(tmp_path, PDMS, 8)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])

    def work(chunk, settings):
        if chunk[0] != paths[0]:
            time.sleep(2)  # still running when the test cancels them
        return D._fit_files(chunk, settings)

    monkeypatch.setattr(D, "WORK", work)
    settings = FitSettings(sensitivity=False).with_table()
    gen = D.fit_files_on_dask(client, list(enumerate(paths)), settings, progress=False)
    slot, _, rows = next(gen)
    assert slot == 0 and not rows[0]["error"]
    keys = [k for k in list(client.futures) if str(k).startswith("afmfit-fit-")]
    assert keys, "every chunk was done before the test could cancel one"
    client.cancel([distributed.Future(k, client) for k in keys])
    with pytest.raises(afmfit.InputError, match="cancelled the batch.*--resume"):
        for _, _, rows in gen:
            assert not any(r["error"] for r in rows)


def test_unreachable_paths_fail_clearly(client, tmp_path):
    from afmfit.distributed import fit_files_on_dask

    with pytest.raises(afmfit.InputError, match="reachable from the workers"):
        next(fit_files_on_dask(client, [(0, str(tmp_path / "gone.csv"))], {},
                               progress=False))


def test_workers_that_cannot_run_afmfit_fail_clearly(client, monkeypatch):
    """What a worker without afmfit (or a dependency) raises on the first task: one line."""
    import cloudpickle

    import afmfit.dask_client as D

    def broken(paths, folder=False):
        raise ModuleNotFoundError("No module named 'afmfit'")

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    monkeypatch.setattr(D, "_missing_paths", broken)
    with pytest.raises(afmfit.InputError,
                       match="cannot run afmfit \\(ModuleNotFoundError: No module named"):
        D.check_reachable(client, [str(PDMS)])


def test_unreachable_files_fail_clearly_and_leave_no_journal(tmp_path, monkeypatch):
    """Workers that cannot open the files: one line, exit 2, and no journal to 'resume'."""
    import afmfit.dask_client as D

    monkeypatch.setattr(D, "_missing_paths", lambda paths, folder=False: list(paths))
    out = tmp_path / "rows.csv"
    res = CliRunner().invoke(main, ["fit", str(PDMS), "--out", str(out), "--dask", "local:1",
                                    "--quiet"])
    assert res.exit_code == 2 and "reachable from the workers" in res.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_slurm_example_imports_what_afmfit_has():
    """docs/examples/slurm_fit.py is not run in CI: at least every afmfit name it imports
    exists (a moved function would break it silently)."""
    import ast
    import importlib

    tree = ast.parse((ROOT / "docs" / "examples" / "slurm_fit.py").read_text(encoding="utf-8"))
    found = [(node.module, alias.name) for node in ast.walk(tree)
             if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("afmfit")
             for alias in node.names]
    assert found
    for module, name in found:
        assert hasattr(importlib.import_module(module), name), f"{module}.{name}"


def test_cli_dask_option_and_missing_dask(monkeypatch, tmp_path):
    res = CliRunner().invoke(main, ["fit", str(PDMS), "--dask", "local:0"])
    assert res.exit_code == 2 and "local:N with N >= 1" in res.stderr
    monkeypatch.setitem(sys.modules, "distributed", None)
    res = CliRunner().invoke(main, ["fit", str(PDMS), "--dask", "local:2"])
    assert res.exit_code == 2
    assert res.stderr.strip() == ("afmfit: error: --dask needs dask.distributed: "
                                  "pip install 'afmfit[dask]'")


# ---------------------------------------------------------------------------- the journal
def test_journal_keeps_units_and_drops_a_half_written_tail(tmp_path):
    path = tmp_path / "out.csv.journal"
    j = Journal(path, {"a": 1})
    j.record("f1", [{"E_Pa": 1.0}])
    j.record("f2", [{"E_Pa": 2.0}])
    with open(path, "ab") as fh:
        fh.write(b'{"unit": "f3", "rows": [{"E_')  # killed while writing
    with pytest.raises(afmfit.InputError, match="--resume"):
        Journal(path, {"a": 1})
    with pytest.raises(afmfit.InputError, match="other settings"):
        Journal(path, {"a": 2}, resume=True)
    again = Journal(path, {"a": 1}, resume=True)
    assert again.done == {"f1": [{"E_Pa": 1.0}], "f2": [{"E_Pa": 2.0}]}
    again.record("f3", [{"E_Pa": 3.0}])
    assert again.get("f3") is None  # recorded on disk, not kept in memory
    assert Journal(path, {"a": 1}, resume=True).get("f3") == [{"E_Pa": 3.0}]


def _read_csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))


def test_killed_client_resumes_to_the_same_file(tmp_path):
    """SIGKILL the CLI mid-batch; --resume fits only the rest; the CSV equals an uninterrupted
    run's, byte for byte (three batches of the curves fitted together: the journal has
    the first before the last is fitted)."""
    from afmfit.fitting.many import BATCH_CURVES

    paths = _copies(tmp_path, SPOT3, 3 * BATCH_CURVES)
    args = [*paths, "--r", "10e-6", "--t", "0", "--quiet"]
    full = tmp_path / "full.csv"
    res = CliRunner().invoke(main, ["fit", *args, "--out", str(full)])
    assert res.exit_code == 0, res.stderr
    out = tmp_path / "cut.csv"
    journal = Path(str(out) + ".journal")
    cmd = [sys.executable, "-m", "afmfit", "fit", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_bytes().count(b"\n") >= 6:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the batch ended before it could be killed"
    proc.kill()
    proc.wait()
    assert not out.exists() and journal.exists()
    n_done = journal.read_bytes().count(b"\n") - 1
    assert 5 <= n_done < len(paths)
    res = CliRunner().invoke(main, ["fit", *args, "--out", str(out)])
    assert res.exit_code == 2 and "--resume" in res.stderr
    res = CliRunner().invoke(main, ["fit", *args, "--out", str(out), "--resume"])
    assert res.exit_code == 0, res.stderr
    assert out.read_bytes() == full.read_bytes()
    assert not journal.exists()
    assert _read_csv(out)[0][0] == "file"


# ---------------------------------------------------------------------------- build-table
def test_dask_table_build_equals_local_build(client, tmp_path):
    """The same small grid (two groups) built locally and on the cluster: the same content
    hash, i.e. the same bits in every slice."""
    kw = dict(n_tau=6, n_delta=6, accuracy=3e-2, nus=(0.5,), contacts=("frictionless",
              "bonded"), progress=False)
    local = afmfit.build_table(tmp_path / "local.h5", **kw)
    remote = afmfit.build_table(tmp_path / "dask.h5", client=client, **kw)
    assert sorted(remote.slices) == sorted(local.slices) and len(local.slices) == 2
    assert remote.content_hash == local.content_hash
    assert remote.accuracy == local.accuracy


def test_ctrl_c_on_a_dask_batch_resumes_to_the_same_file(tmp_path):
    """Ctrl-C (SIGINT) the client of a --dask local:2 batch: it says how to resume, keeps the
    journal, shuts its cluster down; --resume (on the cluster again) gives the uninterrupted
    file."""
    paths = _copies(tmp_path, SPOT3, 40)
    args = [*paths, "--r", "10e-6", "--t", "0", "--quiet"]
    full = tmp_path / "full.csv"
    assert CliRunner().invoke(main, ["fit", *args, "--out", str(full)]).exit_code == 0
    out = tmp_path / "cut.csv"
    journal = Path(str(out) + ".journal")
    cmd = [sys.executable, "-m", "afmfit", "fit", *args, "--out", str(out), "--dask", "local:2"]
    # the child's Ctrl-C as a terminal's: a suite started in the background of a shell
    # without job control passes SIGINT on ignored, and Python then leaves it ignored (set in
    # the child itself: a preexec_fn is unsafe while this process has threads)
    interruptible = [sys.executable, "-c", "import runpy, signal, sys; "
                     "signal.signal(signal.SIGINT, signal.default_int_handler); "
                     "sys.argv = ['afmfit'] + sys.argv[1:]; "
                     "runpy.run_module('afmfit', run_name='__main__')", *cmd[3:]]
    proc = subprocess.Popen(interruptible, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the batch ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "--resume" in err.splitlines()[-1] and "Traceback" not in err, err
    assert not out.exists() and journal.exists()
    res = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert out.read_bytes() == full.read_bytes()
