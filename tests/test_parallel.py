"""The --jobs workers run one BLAS thread in every BLAS library, loaded before or after they
start (afmfit.parallel): several pools busy-waiting on the same cores slow each other down,
and another thread count sums in another order (rows ~1 ulp apart)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from afmfit.parallel import pin_loaded_blas_threads, single_blas_thread_env


def _blas_threads(_):
    import scipy.linalg  # noqa: F401 - a library a fit may load after the worker started
    from threadpoolctl import threadpool_info

    return [(info["filepath"], info["num_threads"]) for info in threadpool_info()
            if info["user_api"] == "blas"]


def test_workers_run_one_blas_thread_in_libraries_loaded_before_and_after_they_start():
    with single_blas_thread_env(), ProcessPoolExecutor(
            max_workers=2, initializer=pin_loaded_blas_threads) as ex:
        seen = list(ex.map(_blas_threads, range(2)))
    for libs in seen:
        assert len(libs) >= 2  # numpy's OpenBLAS and scipy's
        assert all(n == 1 for _, n in libs), libs


#: what _dying_group kills on (set by the test; forked workers inherit it)
_DYING: dict = {}


def _dying_group(args):
    """batch._work_group, but a worker process (not the test's) exits on the item the test
    names: a module-level function, so that the pool can send it to its workers."""
    import os

    if os.getpid() != _DYING["parent"] and any(_DYING["killer"](x) for x in args[0]):
        os._exit(3)
    return _DYING["work"](args)


def test_a_worker_that_dies_costs_only_its_file_or_its_curve(tmp_path, monkeypatch):
    """A worker process killed while it fits one item (``os._exit`` in the forked worker, as
    a crash in a library or the system's out-of-memory killer would) costs only that item:
    every other row is the one ``jobs=1`` gives, and the item gets one error row saying its
    worker died. For whole files (a folder of the spot3 JPK curve, files shared out two to a
    task), and for one curve of a force map shared out in ranges of curves (the range is
    split to find it). The items the death took down are fitted again as suspects, then
    alone, each death a fresh pool: a handful of pools, not one per item left (the recovery
    until 2026-12-22 started 36 for the folder)."""
    import os
    import shutil

    from afmfit import batch
    from afmfit.curves.jpk_maps import repeat_map

    data = Path(__file__).parent / "data"
    folder = tmp_path / "files"
    folder.mkdir()
    for i in range(40):
        shutil.copy(data / "fmt-jpk-fd_spot3-0192.jpk-force", folder / f"s{i:02d}.jpk-force")
    fmap = repeat_map(data / "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
                      tmp_path / "m.jpk-force-map", batch.STREAM_MIN_CURVES + 8)
    work, pool = batch._work_group, batch._pool
    _DYING["parent"], _DYING["work"] = os.getpid(), work

    kw = dict(r=10e-6, t=0.0, sensitivity=False, progress=False)
    # (batch, kills its worker, the row of the item killed, that row's curve number: a whole
    # file's error row has none, as a load error's; the pools started: the first and one per
    # death after it)
    cases = [(str(folder), lambda x: isinstance(x, str) and x.endswith("s07.jpk-force"),
              lambda r: r["file"].endswith("s07.jpk-force"), None,
              # deaths: in the first pool (the killer's task of two files and another);
              # of s07 among the four files fitted again as suspects, two at a time; of s07
              # alone (the other suspect beside it went alone first); the rest in a fresh pool
              [2, 2, 2, 2]),
             (str(fmap), lambda x: isinstance(x, batch._Range) and x.start <= 13 < x.stop,
              lambda r: r["curve"] == 13, 13,
              # ranges of 3 curves (40 over 8 per worker), one range a task: deaths in the
              # first pool, of the range 12-14 as a suspect, of it alone; then its halves
              # alone, each in a pool of its own (12; 13-14, which dies; 13, which dies; 14);
              # the rest in a fresh pool
              [2, 2, 2, 1, 1, 1, 1, 2])]
    for target, killer, is_killed, killed_curve, pools_started in cases:
        alone = batch.fit_paths([target], jobs=1, **kw)
        _DYING["killer"] = killer
        monkeypatch.setattr(batch, "_work_group", _dying_group)
        pools = []
        monkeypatch.setattr(batch, "_pool", lambda n, seen=pools: seen.append(n) or pool(n))
        rows = batch.fit_paths([target], jobs=2, **kw)
        monkeypatch.setattr(batch, "_work_group", work)
        assert pools == pools_started
        assert len(rows) == len(alone) > 16
        for a, b in zip(alone, rows, strict=True):
            assert a["file"] == b["file"]
            if is_killed(b):
                assert b["curve"] == killed_curve and b["E_Pa"] is None
                assert "worker process" in b["error"]
                assert "died" in b["error"] and b["error_stage"] == "fit"
            else:
                assert b["error"] is None and b["E_Pa"] == a["E_Pa"]
                assert b["curve"] == a["curve"]
        assert sum(map(is_killed, rows)) == 1


def test_a_journal_resumes_with_another_number_of_workers(tmp_path, monkeypatch):
    """A batch interrupted while its files were fitted in this process (``jobs=1``, curve by
    curve: one CPU) and resumed with two workers (which share whole files out), and the
    other way round, as when a batch is resumed on another machine: the journal's units are
    read, only the rest is fitted (each unit once in the journal), and the rows are those of
    an uninterrupted run. Until 2026-12-22 the other way of sharing out named its units
    otherwise and fitted everything again. A journal of whole files resumed with
    ``jobs="auto"`` on a machine with more CPUs than a quarter of the files (16 simulated)
    still uses workers, as many as its curves call for."""
    import json
    import shutil

    from afmfit import batch

    data = Path(__file__).parent / "data"
    paths = []
    for i in range(40):  # 4 files or more per worker: whole files go to the workers; more
        # than the 16 curves this process fits at a time, so that some are left to resume
        paths.append(str(tmp_path / f"s{i}.jpk-force"))
        shutil.copy(data / "fmt-jpk-fd_spot3-0192.jpk-force", paths[-1])
    kw = dict(r=10e-6, t=0.0, sensitivity=False, progress=False)
    full = json.dumps(batch.fit_paths(paths, jobs=1, **kw))
    for first, then in ((1, 2), (2, 1)):
        journal = tmp_path / f"{first}then{then}.journal"
        rows = batch.iter_fit_paths(paths, jobs=first, journal=journal, **kw)
        assert [next(rows)["file"] for _ in range(3)] == paths[:3]
        rows.close()
        units = [json.loads(line)["unit"] for line in journal.read_text().splitlines()[1:]]
        assert 3 <= len(units) < len(paths)
        resumed = list(batch.iter_fit_paths(paths, jobs=then, journal=journal, resume=True,
                                            **kw))
        assert json.dumps(resumed) == full
        units = [json.loads(line)["unit"] for line in journal.read_text().splitlines()[1:]]
        assert len(units) == len(set(units)) == len(paths), (first, then, units)
    from afmfit import parallel

    journal = tmp_path / "auto.journal"
    rows = batch.iter_fit_paths(paths, jobs=2, journal=journal, **kw)
    assert [next(rows)["file"] for _ in range(3)] == paths[:3]
    rows.close()
    pools, pool = [], batch._pool
    monkeypatch.setattr(parallel, "available_cpus", lambda: 16)
    monkeypatch.setattr(batch, "_pool", lambda n: pools.append(n) or pool(n))
    resumed = list(batch.iter_fit_paths(paths, jobs="auto", journal=journal, resume=True, **kw))
    assert json.dumps(resumed) == full
    assert pools == [parallel.auto_jobs(len(paths))] and pools[0] > 1


def _square_or_fail(args):
    """A task of surviving_results: each item squared; the worker exits on an item in
    args[1]["die"], raises on one in args[1]["raise"] (module level: sent to workers)."""
    import os

    items, how = args
    if os.getpid() != how["parent"] and any(x in how["die"] for x in items):
        os._exit(3)
    if any(x in how["raise"] for x in items):
        raise ValueError("a bug in the task")
    return [x * x for x in items]


@pytest.mark.parametrize("jobs", [2, 4])
def test_the_pool_survives_deaths_and_raising_tasks(jobs):
    """workerpool.surviving_results with 4 workers (more than this machine's CPUs need not
    be) or 2: two items whose worker dies each time and one whose task raises, among 60 in
    groups of 3: every other item's result comes back exactly once, the three get the
    caller's last word (with the exception they ended with)."""
    import os
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool
    from contextlib import contextmanager

    from afmfit.workerpool import surviving_results

    how = {"parent": os.getpid(), "die": {7, 41}, "raise": {23}}
    pools = []

    @contextmanager
    def pool(n):
        pools.append(n)
        with ProcessPoolExecutor(max_workers=n) as ex:
            yield ex

    groups = [list(range(i, i + 3)) for i in range(0, 60, 3)]
    got = {}
    for items, res in surviving_results(
            groups, _square_or_fail, lambda items: (items, how), jobs,
            lambda x, exc: ("last word", type(exc).__name__), pool=pool):
        for x, r in zip(items, res, strict=True):
            assert x not in got
            got[x] = r
    assert sorted(got) == list(range(60))
    for x in range(60):
        if x in how["die"]:
            assert got[x] == ("last word", BrokenProcessPool.__name__)
        elif x in how["raise"]:
            assert got[x] == ("last word", "ValueError")
        else:
            assert got[x] == x * x
    assert set(pools) == {jobs}


def test_a_pool_that_cannot_start_processes_is_one_clear_error():
    """A fork that fails (the system out of memory) is an AfmfitError, one line saying how to
    go on, not an OSError's traceback."""
    from contextlib import contextmanager

    from afmfit.errors import AfmfitError
    from afmfit.workerpool import surviving_results

    class NoFork:
        def submit(self, *a, **k):
            raise OSError(12, "Cannot allocate memory")

    @contextmanager
    def pool(n):
        yield NoFork()

    with pytest.raises(AfmfitError, match=r"cannot start worker processes .*--jobs 1") as err:
        list(surviving_results([[1, 2]], _square_or_fail, lambda items: (items, {}), 2,
                               lambda x, exc: None, pool=pool))
    assert "\n" not in str(err.value)
