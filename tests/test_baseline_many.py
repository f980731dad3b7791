"""The baselines of a batch of segments (afmfit.curves.baseline_many) against the reference
segment by segment (afmfit.curves.preprocess.fit_baseline), on every segment of the real
files in tests/data that load without options, the shipped samples, and variants of them
(no tilt, a window limit, very short segments).

The same windows, methods, contact indices, iterations and reasons; the line, σ and the
slope's standard error to 1e-12 relative, its significance to 1e-10 (the sums differ from the
reference's pairwise ``ndarray.sum`` in rounding only; the largest differences seen were
4e-16 and 3e-14, 2026-12-24). A segment's baseline is the same to the last bit alone and in
any batch.
"""

from pathlib import Path

import numpy as np
import pytest

from afmfit.curves import load_curves
from afmfit.curves import preprocess as pp
from afmfit.curves.baseline_many import BaselineRequest, fit_baseline_many

ROOT = Path(__file__).resolve().parents[1]
FILES = ["fmt-jpk-fd_spot3-0192.jpk-force",
         "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force",
         "fmt-jpk-fd_map-data-reference-points.jpk-force-map",
         "fmt-jpk-fd_map0d_extracted.jpk-force-map", "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
         "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series",
         "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data",
         "fmt-chiaro-txt_AEBP1_Indentation_002.txt", "fmt-hdf5-fd_version_0.13.3.h5",
         "fmt-igor-fd_SiN_FD_plot.ibw", "fmt-igor-fd_U3_3_p10004.ibw",
         "fmt-tab-fd_version_0.13.3.tab"]
SAMPLES = ["pdms_sharp_tip.csv", "noisy.csv", "colloid_cell.csv", "soft_gel.csv",
           "tilted_baseline.csv"]


def _requests():
    paths = [ROOT / "tests" / "data" / f for f in FILES]
    paths += [ROOT / "sample_curves" / s for s in SAMPLES]
    out = []
    for path in paths:
        for curve in load_curves(str(path)):
            for segment in ("approach", "retract"):
                if segment == "retract" and curve.retract is None:
                    continue
                out.append(next(pp.prepare_steps(curve, segment)))
    return out


@pytest.fixture(scope="module")
def requests_made():
    base = _requests()
    assert len(base) >= 30
    variants = [BaselineRequest(r.x, r.force, tilt=False) for r in base[:12]]
    variants += [BaselineRequest(r.x, r.force, limit=max(3, r.x.size // 3)) for r in base[:12]]
    r0 = base[0]
    variants += [BaselineRequest(r0.x[:2], r0.force[:2]), BaselineRequest(r0.x[:12], r0.force[:12])]
    return base + variants


def test_each_segment_gets_the_reference_baseline(requests_made, monkeypatch):
    wells = []
    real = pp._contact_estimate

    def counted(*a):
        wells.append(1)
        return real(*a)

    monkeypatch.setattr(pp, "_contact_estimate", counted)
    got = fit_baseline_many(requests_made)
    n_wells = len(wells)
    monkeypatch.undo()
    tilted = 0
    for rq, g in zip(requests_made, got, strict=True):
        ref = pp.fit_baseline(rq.x, rq.force, tilt=rq.tilt, limit=rq.limit)
        assert (g.n_points, g.method, g.contact_index, g.iterations, g.converged, g.reason) == \
            (ref.n_points, ref.method, ref.contact_index, ref.iterations, ref.converged,
             ref.reason)
        for key in ("slope_N_per_m", "offset_N", "noise_N", "slope_se_N_per_m"):
            assert getattr(g, key) == pytest.approx(getattr(ref, key), rel=1e-12, abs=0,
                                                       nan_ok=True)
        assert g.tilt_significance == pytest.approx(ref.tilt_significance, rel=1e-10,
                                                   nan_ok=True)
        tilted += g.method == "offset+tilt"
    assert tilted >= 3 and tilted <= len(got) - 3  # both kinds of window fit
    assert n_wells >= 1  # an adhesion well before the contact takes the reference's code


def test_a_segments_baseline_does_not_depend_on_the_others_in_its_batch(requests_made):
    together = fit_baseline_many(requests_made)
    backwards = fit_baseline_many(requests_made[::-1])[::-1]
    for rq, a, b in zip(requests_made, together, backwards, strict=True):
        assert a == b == rq.solve()


def test_prepare_is_its_steps_run_alone():
    (curve,) = load_curves(str(ROOT / "tests" / "data" / FILES[0]))
    prepared = pp.prepare(curve, "approach")
    steps = pp.prepare_steps(curve, "approach")
    rq = next(steps)
    with pytest.raises(StopIteration) as stop:
        steps.send(pp.fit_baseline(rq.x, rq.force, tilt=rq.tilt, limit=rq.limit))
    ref = stop.value.value
    assert prepared.baseline.n_points == ref.baseline.n_points
    np.testing.assert_allclose(prepared.force_N, ref.force_N, rtol=0, atol=1e-12 * np.ptp(
        ref.force_N))
