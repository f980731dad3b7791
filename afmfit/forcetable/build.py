"""`afmfit build-table`: compute the force table with the FEM, checkpointed and resumable.

One mesh per (nu, contact) group, graded out to the domain the largest tau needs, condensed
once; then one exact linear-path sweep per tau ("slice"), each saved atomically under
<out>.partial/ so that an interrupted build resumes losing nothing done. The final HDF5 file
appears (temp file + rename) only when complete. For frictionless contact with the linearised
tension, nu enters only through E* on a half-space: one group serves every nu, and the build
measures that claim (a check solve at another nu) instead of assuming it.

Each frictionless group also gets its adhesive group (K, K', delta_1, F_1 per tau on a grid of
a/r, :mod:`afmfit.forcetable.adhesive_build`), computed on the same mesh after its slices and
checkpointed the same way. `seed_partial` writes the checkpoints of an existing table's
slices (same grid and solver settings) into the checkpoint folder, so that a resumed build
computes only what that table lacks (``build-table --from-table``).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from .. import __version__
from .. import reference as ref
from ..atomic import atomic_path
from ..errors import InputError
from ..parallel import one_blas_thread, pin_blas_threads, single_blas_thread_env
from ..scene import Scene, plan
from . import SCHEMA, SCHEMA_VERSION, TIP, adhesive_build, content_hash, slice_name
from .adhesive import GROUP as ADHESIVE_GROUP


def _atomic_save_npy(path: Path, arr: np.ndarray):
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, arr)
        fh.flush()
        os.fsync(fh.fileno())


def group_settings(nu: float, contact: str, tau_max: float, delta_min: float, accuracy: float
                   ) -> tuple[dict, list]:
    """Solver settings of one (nu, contact) group, chosen by the planner for its hardest slice."""
    scene = Scene(r=1.0, E=1.0 - nu * nu, nu=nu, t=tau_max, contact=contact,
                  delta_min=delta_min, delta_max=0.5, accuracy=accuracy, surface="linear")
    p = plan(scene, [delta_min, 0.5], model="fem")
    return p.settings, p.reasons


def _model(job: dict):
    from ..fem.solve import IndentationModel, SolverSettings

    return IndentationModel(SolverSettings(**job["settings"]))


def _run_slices(job: dict, model, indices, queue=None) -> None:
    """The τ slices `indices` of one group, each checkpointed atomically (skipped if done)."""
    part = Path(job["partial"])
    part.mkdir(parents=True, exist_ok=True)
    taus = np.array(job["tau"])
    deltas = np.array(job["delta"])
    sned = ref.sneddon_force(deltas, 1.0, 1.0)
    for i in indices:
        f = part / f"tau_{i:04d}.npy"
        if not f.exists():
            res = model.sweep(float(taus[i]), deltas)
            if not np.all(res.force > 0):
                raise RuntimeError(f"non-positive force in slice {job['name']} tau={taus[i]:g}")
            _atomic_save_npy(f, np.log(res.force / sned))
        if queue is not None:
            queue.put(1)


def _run_checks(job: dict, model) -> dict:
    """Direct solves at mid-cells (τ and δ between grid points), the t = 0 edge, the ν check."""
    taus = np.array(job["tau"])
    deltas = np.array(job["delta"])
    sned = ref.sneddon_force(deltas, 1.0, 1.0)
    lt, ld = np.log(taus), np.log(deltas)
    t_mid = np.exp(0.5 * (lt[1:] + lt[:-1]))[:: max(1, len(taus) // 8)]
    d_mid = np.exp(0.5 * (ld[1:] + ld[:-1]))[:: max(1, len(deltas) // 10)]
    checks = []
    for tau in t_mid:
        res = model.sweep(float(tau), d_mid)
        checks.append(np.log(res.force / ref.sneddon_force(d_mid, 1.0, 1.0)))
    edge = model.sweep(0.0, deltas)
    edge_err = float(np.abs(edge.force / sned - 1).max())
    out = {"name": job["name"], "t_mid": t_mid.tolist(), "d_mid": d_mid.tolist(),
           "checks": np.array(checks).tolist(), "sneddon_edge_error": edge_err,
           "timings": model.timings, "n_dofs": model.n_dofs}
    other = None
    if job.get("nu_check") is not None:
        from ..fem.solve import IndentationModel, SolverSettings

        other = IndentationModel(SolverSettings(**{**job["settings"], "nu": job["nu_check"],
                                                   "mixed": None}))
        diffs = []
        for tau in t_mid[:: max(1, len(t_mid) // 3)]:
            a = model.sweep(float(tau), d_mid).force
            b = other.sweep(float(tau), d_mid).force
            diffs.append(float(np.abs(b / a - 1).max()))
        out["nu_check"] = {"nu": job["nu_check"], "max_rel_diff": max(diffs)}
    if job.get("adhesive"):
        out["adhesive_checks"] = adhesive_build.checks(job, model, other)
    return out


def _run_group(job: dict, queue=None) -> dict:
    """Worker: all slices of one group; returns its check errors (runs in a subprocess)."""
    if job.get("pin_threads"):
        pin_blas_threads()  # and the workers inherit *_NUM_THREADS=1 from _execute
    t0 = time.perf_counter()
    model = _model(job)
    _run_slices(job, model, range(len(job["tau"])), queue)
    if job.get("adhesive"):
        adhesive_build.run_rows(job, model, _atomic_save_npy, queue)
    out = _run_checks(job, model)
    out["build_s"] = time.perf_counter() - t0
    return out


def _dask_slices(job: dict, indices: list[int]) -> int:
    """On a Dask worker: a chunk of one group's slices (the model is built per chunk)."""
    _run_slices(job, _model(job), indices)
    return len(indices)


def _dask_checks(job: dict) -> dict:
    """On a Dask worker: one group's adhesive rows (if any) and its checks."""
    t0 = time.perf_counter()
    model = _model(job)
    if job.get("adhesive"):
        adhesive_build.run_rows(job, model, _atomic_save_npy)
    out = _run_checks(job, model)
    out["adhesive_rows"] = len(job["tau"]) + 1 if job.get("adhesive") else 0
    out["build_s"] = time.perf_counter() - t0
    return out


def build_table(out, *, tau_min=1e-4, tau_max=1e3, n_tau=43, delta_min=1e-3, delta_max=0.5,
                n_delta=100, nus=(0.5,), contacts=("frictionless",), accuracy=1e-3, jobs=1,
                resume=False, command_line="", progress=True, client=None) -> Path:
    """Build the force table into `out` (schema: :mod:`afmfit.forcetable`, docs/table.md).

    Parameters
    ----------
    out : path
        The HDF5 file to write (appears only when complete).
    tau_min, tau_max, n_tau : float, float, int
        Log-spaced grid of tau = t / (r E*).
    delta_min, delta_max, n_delta : float, float, int
        Log-spaced grid of delta / r (0 < delta_min < delta_max <= 1).
    nus, contacts : sequences
        Poisson's ratios and contact conditions to tabulate.
    accuracy : float
        Wanted relative accuracy; the planner picks the mesh and domain for it.
    jobs : int
        Local worker processes.
    resume : bool
        Continue an interrupted build from ``<out>.partial/``.
    command_line : str
        Recorded in the file's attributes.
    progress : bool
        Progress bar on stderr.
    client : distributed.Client, optional
        Compute the tau slices on its workers in chunks (they write the checkpoints, so
        `out`'s folder must be reachable from them).

    Returns
    -------
    Path
        `out`.

    Raises
    ------
    InputError
        Bad grid options, or a checkpoint folder of another build (or without `resume`).
    """
    out = Path(out)
    if jobs < 1:
        raise InputError("--jobs must be >= 1")
    taus, deltas, groups, manifest = _plan(tau_min, tau_max, n_tau, delta_min, delta_max,
                                           n_delta, nus, contacts, accuracy)
    partial = Path(str(out) + ".partial")
    _open_partial(partial, manifest, resume)

    t0 = time.perf_counter()
    total = sum(n_tau + (n_tau + 1 if g["adhesive"] else 0) for g in groups)
    jobs_list = [{**g, "tau": taus.tolist(), "delta": deltas.tolist(),
                  "partial": str(partial / g["name"]), "pin_threads": jobs > 1}
                 for g in groups]
    if client is not None:
        results = _execute_dask(client, jobs_list, total, progress)
    else:
        results = _execute(jobs_list, jobs, total, progress)
    slices, attrs_by, accuracy_measured = _assemble(groups, results, partial, taus, deltas)
    adhesive = {g["name"]: _assemble_adhesive(g, j, res)
                for g, j, res in zip(groups, jobs_list, results, strict=True) if g["adhesive"]}
    h = content_hash(taus, deltas, slices)
    import h5py

    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update({"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
                        "afmfit_version": __version__,
                        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                        "command_line": command_line,
                        "build_wall_time_s": time.perf_counter() - t0,
                        "content_hash": h, "accuracy": accuracy_measured,
                        "accuracy_requested": accuracy,
                        "model": f"{TIP.description} on a linear elastic body "
                                 "with linearised constant surface tension; ln(F/F_Sneddon)",
                        "tip": TIP.name,
                        "tau_min": tau_min, "tau_max": tau_max, "delta_min": delta_min,
                        "delta_max": delta_max})
        f.create_dataset("tau", data=taus)
        f.create_dataset("delta_over_r", data=deltas)
        grp = f.create_group("slices")
        for name, lr in slices.items():
            g = grp.create_group(name)
            g.create_dataset("log_ratio", data=lr)
            g.attrs.update(attrs_by[name])
        if adhesive:
            grp = f.create_group(ADHESIVE_GROUP)
            for name, (data, attrs) in adhesive.items():
                g = grp.create_group(name)
                for key, arr in data.items():
                    g.create_dataset(key, data=arr)
                g.attrs.update(attrs)
    shutil.rmtree(partial, ignore_errors=True)
    return out


def _plan(tau_min, tau_max, n_tau, delta_min, delta_max, n_delta, nus, contacts, accuracy):
    """(tau grid, delta grid, groups, manifest) of a build; InputError for bad options."""
    if not (0 < tau_min < tau_max) or n_tau < 4 or n_delta < 4:
        raise InputError("need 0 < --tau-min < --tau-max, --n-tau >= 4 and --n-delta >= 4")
    if not (0 < delta_min < delta_max <= 1.0):
        raise InputError("need 0 < delta-min < --delta-max <= 1 (fractions of r)")
    taus = np.geomspace(tau_min, tau_max, n_tau)
    deltas = np.geomspace(delta_min, delta_max, n_delta)
    nus = sorted({float(n) for n in nus})
    groups = _groups(nus, contacts, tau_max, delta_min, accuracy)
    manifest = {"tau": taus.tolist(), "delta": deltas.tolist(),
                "groups": [{k: g[k] for k in ("name", "settings")} for g in groups],
                "adhesive": {"groups": [g["name"] for g in groups if g["adhesive"]],
                             "a_max": adhesive_build.A_MAX, "n_a": adhesive_build.N_A},
                "accuracy": accuracy, "afmfit_version": __version__}
    return taus, deltas, groups, manifest


def _assemble_adhesive(group: dict, job: dict, res: dict):
    """({dataset: array}, attrs) of one adhesive group from its checkpoints and checks."""
    taus, a, arrays = adhesive_build.load_rows(job)
    attrs = adhesive_build.group_attrs(group, {"checks": res["adhesive_checks"],
                                               "build_s": res["build_s"]}, taus, a, arrays)
    return {"tau": taus, "a_over_r": a, **arrays}, attrs


def seed_partial(source, out, *, tau_min=1e-4, tau_max=1e3, n_tau=43, delta_min=1e-3,
                 delta_max=0.5, n_delta=100, nus=(0.5,), contacts=("frictionless",),
                 accuracy=1e-3) -> list[str]:
    """Checkpoints of `out`'s build (same options as :func:`build_table`) from the table
    `source`: every slice whose grid and solver settings match is written as done, so that
    ``build_table(out, ..., resume=True)`` computes only the rest (e.g. adhesive groups).

    Returns
    -------
    list of str
        The names of the groups taken from `source`.

    Raises
    ------
    InputError
        A checkpoint folder already exists, or `source` has another tau or delta grid.
    """
    from . import load_table

    src = load_table(source)
    taus, deltas, groups, manifest = _plan(tau_min, tau_max, n_tau, delta_min, delta_max,
                                           n_delta, nus, contacts, accuracy)
    if not (np.array_equal(src.tau, taus) and np.array_equal(src.delta, deltas)):
        raise InputError(f"{source} has another tau or delta grid than these options: give "
                         "build-table the options it was built with")
    partial = Path(str(out) + ".partial")
    if partial.exists():
        raise InputError(f"an interrupted build is in {partial}: resume it with --resume, or "
                         "delete that folder to seed it from another table")
    _open_partial(partial, manifest, resume=False)
    taken = []
    for g in groups:
        sl = src.slices.get(g["name"])
        if sl is None or json.loads(sl.attrs["settings"])["solver"] != g["settings"]:
            continue
        part = partial / g["name"]
        part.mkdir(parents=True, exist_ok=True)
        for i in range(taus.size):
            _atomic_save_npy(part / f"tau_{i:04d}.npy", np.ascontiguousarray(sl.log_ratio[i]))
        taken.append(g["name"])
    return taken


def _groups(nus, contacts, tau_max, delta_min, accuracy) -> list[dict]:
    """One mesh group per (nu, contact): frictionless serves every nu (checked at another)."""
    groups = []
    for contact in dict.fromkeys(contacts):
        group_nus = [max(nus)] if contact == "frictionless" else nus
        for nu in group_nus:
            settings, reasons = group_settings(nu, contact, tau_max, delta_min, accuracy)
            groups.append({"name": slice_name(nu, contact), "nu": nu, "contact": contact,
                           "settings": settings, "reasons": reasons,
                           "nu_independent": contact == "frictionless",
                           "adhesive": contact == "frictionless",
                           "nu_check": (min(nus) if min(nus) < nu else 0.3)
                           if contact == "frictionless" else None})
    return groups


def _open_partial(partial: Path, manifest: dict, resume: bool) -> None:
    """Create the checkpoint folder, or check that the one there is this build's."""
    mpath = partial / "manifest.json"
    if partial.exists():
        if not resume:
            raise InputError(f"an interrupted build is in {partial}: rerun with --resume to "
                             "continue it, or delete that folder to start again")
        old = json.loads(mpath.read_text()) if mpath.exists() else None
        if old != json.loads(json.dumps(manifest)):
            raise InputError(f"{partial} holds a build with other settings; use the same "
                             "options to resume, or delete that folder")
    else:
        partial.mkdir(parents=True)
        with atomic_path(mpath) as tmp:
            tmp.write_text(json.dumps(manifest))


def _assemble(groups, results, partial: Path, taus, deltas):
    """(slices, per-slice attributes, measured accuracy) from the checkpoints and checks."""
    from scipy.interpolate import RectBivariateSpline

    n_tau = len(taus)
    slices, attrs_by = {}, {}
    for g, res in zip(groups, results, strict=True):
        part = partial / g["name"]
        lr = np.array([np.load(part / f"tau_{i:04d}.npy") for i in range(n_tau)])
        slices[g["name"]] = lr
        spl = RectBivariateSpline(np.log(taus), np.log(deltas), lr, kx=3, ky=3)
        tm, dm = np.array(res["t_mid"]), np.array(res["d_mid"])
        interp = spl(np.log(tm), np.log(dm))
        check_err = float(np.abs(np.expm1(interp - np.array(res["checks"]))).max())
        attrs_by[g["name"]] = {
            "nu": g["nu"], "contact": g["contact"], "nu_independent": g["nu_independent"],
            "settings": json.dumps({"solver": g["settings"], "plan": g["reasons"],
                                    "n_dofs": res["n_dofs"], "timings": res["timings"],
                                    "nu_check": res.get("nu_check")}),
            "check_max_error": check_err, "sneddon_edge_error": res["sneddon_edge_error"],
            # bonded at nu < 0.5 has no exact t = 0 solution: there the edge value is the
            # physical bonded-vs-frictionless difference, not an error
            "edge_is_error": g["contact"] == "frictionless" or g["nu"] >= 0.5,
            "build_s": res["build_s"]}
    accuracy_measured = max(max(a["check_max_error"],
                                a["sneddon_edge_error"] if a["edge_is_error"] else 0.0)
                            for a in attrs_by.values())
    return slices, attrs_by, accuracy_measured


def _execute(jobs_list, jobs, total, progress):
    from tqdm import tqdm

    bar = tqdm(total=total, desc="tau slices", unit="slice", file=sys.stderr,
               disable=not progress)
    try:
        if jobs == 1 or len(jobs_list) == 1:
            class _Q:
                def put(self, n):
                    bar.update(n)
            # one BLAS thread, as in the workers: the same bits for every --jobs and --dask
            with one_blas_thread():
                return [_run_group(j, _Q()) for j in jobs_list]
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("spawn")
        with single_blas_thread_env(), ctx.Manager() as manager:
            q = manager.Queue()
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as ex:
                futs = [ex.submit(_run_group, j, q) for j in jobs_list]
                done = 0
                while done < total and not all(f.done() for f in futs):
                    try:
                        q.get(timeout=0.2)
                        bar.update(1)
                        done += 1
                    except Exception:  # noqa: BLE001 - queue.Empty from the manager
                        pass
                return [f.result() for f in futs]
    finally:
        bar.close()


def _execute_dask(client, jobs_list, total, progress):
    """The groups' slices in chunks and their checks on a Dask cluster; the checks per group."""
    import math

    from distributed import as_completed
    from tqdm import tqdm

    from ..dask_client import check_reachable, n_workers

    check_reachable(client, [str(Path(jobs_list[0]["partial"]).parent)], folder=True)
    n_tau = len(jobs_list[0]["tau"])
    size = max(1, math.ceil(n_tau * len(jobs_list) / (4 * n_workers(client))))
    futures = {}
    for g, job in enumerate(jobs_list):
        for start in range(0, n_tau, size):
            idx = list(range(start, min(n_tau, start + size)))
            futures[client.submit(_dask_slices, job, idx, pure=False, retries=1)] = None
        futures[client.submit(_dask_checks, job, pure=False, retries=1)] = g
    bar = tqdm(total=total, desc="tau slices", unit="slice", file=sys.stderr,
               disable=not progress)
    results: list = [None] * len(jobs_list)
    try:
        for fut in as_completed(list(futures)):
            g = futures[fut]
            value = fut.result()
            if g is None:
                bar.update(value)
            else:
                results[g] = value
                bar.update(value["adhesive_rows"])
    finally:
        bar.close()
        for fut in futures:
            fut.cancel()
    return results
