"""Force maps are streamed: read one curve at a time, shared out as ranges of curves that the
workers read themselves, so memory does not grow with the number of curves in the file.

- :func:`afmfit.curves.iter_curves` gives what :func:`afmfit.curves.load_curves` gives, curve
  for curve (arrays bitwise, metadata, labels), on every JPK file of tests/data, whole and as
  ranges, with and without a spring-constant override;
- a 40-curve map (the curves of fmt-jpk-fd_map2x2_extracted repeated) fitted through ranges,
  with --jobs 1 and 2, gives the rows of the whole-file path, without the file ever being
  loaded whole; a map broken at one curve keeps the rows of the curves before its range; an
  interrupted batch resumes, range by range, to the rows of an uninterrupted one.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from afmfit import batch
from afmfit.curves import iter_curves, jpk, load_curves
from afmfit.curves.jpk_maps import repeat_map
from afmfit.errors import AfmfitError

DATA = Path(__file__).parent / "data"
MAP = DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
JPK = sorted(p for p in DATA.iterdir() if p.suffix.startswith(".jpk"))
N_MAP = 40  # above batch.STREAM_MIN_CURVES
FIELDS = ("height_m", "tip_position_m", "force_N", "time_s")


def _repeat_map(dst: Path, n: int, edit=None) -> Path:
    return repeat_map(MAP, dst, n, edit)


@pytest.fixture(scope="module")
def big_map(tmp_path_factory) -> Path:
    return _repeat_map(tmp_path_factory.mktemp("map") / "big.jpk-force-map", N_MAP)


def _assert_same_curves(got, ref):
    assert len(got) == len(ref)
    for a, b in zip(got, ref, strict=True):
        assert (a.label, a.index, a.format) == (b.label, b.index, b.format)
        assert a.metadata == b.metadata and a.provenance == b.provenance
        for sa, sb in ((a.approach, b.approach), (a.retract, b.retract)):
            assert (sa is None) == (sb is None)
            if sa is None:
                continue
            for f in FIELDS:
                xa, xb = getattr(sa, f), getattr(sb, f)
                assert (xa is None) == (xb is None)
                if xa is not None:
                    assert xa.tobytes() == xb.tobytes(), f


@pytest.mark.parametrize("path", JPK, ids=lambda p: p.name)
def test_iter_curves_gives_what_load_curves_gives(path):
    for kw in ({}, {"k": 0.05}):
        try:
            ref = load_curves(path, **kw)
        except AfmfitError as exc:  # a file that cannot be fitted says so the same way
            with pytest.raises(AfmfitError) as got:
                n, it, _ = iter_curves(path, **kw)
                list(it)
            assert str(got.value) == str(exc)
            continue
        n, it, streamed = iter_curves(path, **kw)
        # streamed where the fast reader reads the file; afmformats' files are loaded whole
        assert n == len(ref) and streamed == (jpk.jpk_datasets(path) is not None)
        _assert_same_curves(list(it), ref)
        if n > 1:
            n2, it2, _ = iter_curves(path, start=1, stop=n, **kw)
            assert n2 == n
            _assert_same_curves(list(it2), ref[1:])


def test_a_large_map_streams_in_ranges(big_map):
    _, it, streamed = iter_curves(big_map)
    assert streamed
    _assert_same_curves(list(it), load_curves(big_map))
    _, it, _ = iter_curves(big_map, start=17, stop=23)
    assert [c.index for c in it] == list(range(17, 23))


def _rows(paths, **kw):
    return batch.fit_paths([str(p) for p in paths], r=10e-6, t=0.0, sensitivity=False,
                           progress=False, **kw)


@pytest.mark.parametrize("jobs", [1, 2])
def test_map_rows_through_ranges_equal_the_whole_file_path(big_map, monkeypatch, jobs):
    """The rows of the ranges equal the whole-file path's; the map is never loaded whole and
    only ranges (paths and curve numbers) go to the workers."""
    with monkeypatch.context() as m:
        m.setattr(batch, "STREAM_MIN_CURVES", 10 ** 9)
        whole = _rows([big_map], jobs=jobs)
    client_curves = []  # the curves the batch holds itself (to share them out one by one)
    real = batch._curves_or_ranges

    def spy(path, *args):
        got = real(path, *args)
        client_curves.extend(got)
        return got

    monkeypatch.setattr(batch, "_curves_or_ranges", spy)
    ranged = _rows([big_map], jobs=jobs)
    assert client_curves == [], "the map's curves were loaded by the batch, not by its ranges"
    assert len(ranged) == N_MAP and json.dumps(ranged) == json.dumps(whole)
    tasks: list = []
    batch._add_ranges(str(big_map), N_MAP, jobs, None, [], tasks)
    assert all(isinstance(x, batch._Range) for _, x, _ in tasks)
    assert sum(x.stop - x.start for _, x, _ in tasks) == N_MAP


def test_a_map_broken_at_one_curve_keeps_the_rows_before_it(big_map, tmp_path):
    """Curve 35's deflection is truncated: the fast reader stops there. The curves before its
    range are fitted as in the intact map; every curve has its row, none an exception name."""
    def truncate(k, name, data):
        return data[:-2] if k == 35 and name.endswith("segments/1/channels/vDeflection.dat") \
            else data

    broken = _repeat_map(tmp_path / "broken.jpk-force-map", N_MAP, truncate)
    rows = _rows([broken])
    intact = _rows([big_map])
    assert [r["curve"] for r in rows] == list(range(N_MAP))
    tasks: list = []
    batch._add_ranges(str(broken), N_MAP, 1, None, [], tasks)
    start = next(x.start for _, x, _ in tasks if x.start <= 35 < x.stop)
    keys = ("E_Pa", "hertz_E_Pa", "contact_point_m", "rms_N", "quality")
    assert [[r[k] for k in keys] for r in rows[:start]] == \
        [[r[k] for k in keys] for r in intact[:start]]
    for r in rows[start:]:
        msg = r.get("error") or ""
        assert not any(e in msg for e in ("Error:", "Exception", "Traceback")), msg


def test_an_interrupted_map_resumes_range_by_range(big_map, tmp_path):
    journal = tmp_path / "out.csv.journal"
    settings = dict(r=10e-6, t=0.0, sensitivity=False, progress=False)
    full = batch.fit_paths([str(big_map)], **settings)
    it = batch.iter_fit_paths([str(big_map)], journal=journal, **settings)
    first = [next(it) for _ in range(12)]
    it.close()  # interrupted after 12 rows (at least one whole range journaled)
    assert first == full[:12]
    resumed = batch.fit_paths([str(big_map)], journal=journal, resume=True, **settings)
    assert json.dumps(resumed) == json.dumps(full)


def test_streaming_holds_one_curve_at_a_time(big_map):
    """tracemalloc's peak while going through the map's curves one at a time is a few
    curves' arrays, against all of them for load_curves (numpy reports its buffers)."""
    import tracemalloc

    def peak(fn) -> int:
        tracemalloc.start()
        try:
            fn()
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    def stream():
        for _c in iter_curves(big_map)[1]:
            pass

    whole, streamed = peak(lambda: load_curves(big_map)), peak(stream)
    assert streamed < whole / 8, (streamed, whole)


def test_a_map_fitted_in_this_process_hands_on_rows_range_by_range(tmp_path, monkeypatch):
    """``iter_fit`` of a map in one process: its ranges were grouped 16 at a time, so the
    first row came after 1024 curves (a 200-curve map gave every row at once, after 6.7 s).
    Now the rows of each range are handed on when it is done: the first row after one
    range, and the rows those of the whole batch."""
    fmap = _repeat_map(tmp_path / "m.jpk-force-map", 2 * batch.RANGE_CURVES + 2)
    done = []
    real = batch._work_range

    def counted(x, settings):
        done.append(x)
        return real(x, settings)

    monkeypatch.setattr(batch, "_work_range", counted)
    seen_at_first = None
    rows = []
    for row in batch.iter_fit_paths([str(fmap)], r=10e-6, t=0.0, jobs=1, progress=False):
        if seen_at_first is None:
            seen_at_first = len(done)
        rows.append(row)
    assert len(done) >= 3 and seen_at_first == 1
    assert [r["curve"] for r in rows] == list(range(2 * batch.RANGE_CURVES + 2))
    assert not any(r["error"] for r in rows)
