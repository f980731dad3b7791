"""Speed of ``afmfit fit`` (issue 4, "Speed"): whole process, batches, and what costs what.

    OMP_NUM_THREADS=1 python benchmarks/fit_speed.py [--n-sim 1000] [--n-jpk 100] [--jobs 2]
                      [--batch-repeat 4] [--out benchmarks/results/fit_speed.txt]

Measured (wall clock, this machine; best of `--repeat` / `--batch-repeat` runs):

1. one ``afmfit fit sample_curves/pdms_sharp_tip.csv --r 50e-9 --t 4.333e-3`` process, start-up
   included (subprocess), and the import of numpy + scipy.optimize alone for scale;
2. curves per second, whole ``afmfit fit DIR --jobs N --json --quiet`` process, on `--n-sim`
   simulated curves, one CSV file each (table model, t given, E solved for, onset free,
   Jacobian interval; :func:`afmfit.synthetic.synth_curve` +
   :func:`~afmfit.synthetic.write_curve_csv`, the sample_curves/pdms_sharp_tip.csv scene with
   independent noise seeds), with the default onset sensitivity and with
   ``--no-sensitivity``, and with glibc's own malloc thresholds (``GLIBC_TUNABLES`` set, so
   :func:`afmfit.heap.keep_freed_memory` leaves them: the baseline of that setting; the three
   alternate run by run, each with its minor page faults and system time); and on `--n-jpk`
   copies of tests/data/fmt-jpk-fd_spot3-0192.jpk-force
   (Sneddon, t = 0, r = 5 um); plus the in-process per-curve time (one process, no start-up)
   of :func:`afmfit.batch.fit_one` (each curve alone, the baseline) and of
   :func:`afmfit.fitting.many.fit_many` (the curves together, the same rows);
3. loading and preparing the sample CSV, then the costs inside
   :func:`afmfit.fitting.fit_curve` (table model, onset free): full;
   without the onset sensitivity (``sensitivity_shifts=()``); without the Jacobian interval
   (``fitting.modelfit._final_jacobian`` stubbed out, so its cost is the difference); and the
   profile-likelihood interval for comparison.

4. (issue 10) r only, E and t found, all defaults (onset sensitivity on): ``afmfit fit DIR
   --r 50e-9 --jobs N --json --quiet`` on `--n-ronly` copies of
   sample_curves/pdms_sharp_tip.csv, and the same with ``--no-sensitivity``; the in-process
   time per curve of :func:`afmfit.batch.fit_one` for it (each curve alone, the baseline)
   and of :func:`afmfit.fitting.many.fit_many` (32 copies together, the same rows), and the
   model calls and problem
   evaluations of its batched onset re-fits (independent of the load). ``--only-ronly`` runs
   only this and part 5.
5. the engine changes of 2026-12-22 (one fit's Gauss-Newton steps capped at 1 in θ, the exact
   grid check of Hertz/Sneddon quick fits) against the engine before them in the same run
   (:func:`engine_before`): model calls over every curve of sample_curves/ and tests/data
   (load-independent), and the in-process time per curve of the PDMS r-only fit and of the
   spot3 JPK curve at t = 0.

Targets (issue 4): one CSV curve <= 1.0 s whole process; >= 200 curves/s for the table model
with the onset free and a Jacobian interval (--jobs 2, 2 cores). This is a shared virtual
machine that alternates between a fast and a slow state (the same 1000-curve batch, back to
back: 5.5 s or 8.5 s; a lone process barely changes, so it is the second vCPU that slows),
hence the best of several runs, every run's time and the load average in the results.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
AFMFIT = str(Path(sys.executable).with_name("afmfit"))
SAMPLE = ROOT / "sample_curves" / "pdms_sharp_tip.csv"
JPK = ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
#: the pdms_sharp_tip scene (sample_curves/make_samples.py)
R, E, TAU, K, NOISE, DMAX, NPTS, NU = 50e-9, 0.13e6, 0.5, 0.1, 3e-12, 0.3, 400, 0.5
TARGET_ONE_S = 1.0
TARGET_RATE = 200.0
#: issue 11's targets for the same two runs (one CSV curve's whole process; 1000 simulated
#: curves, defaults, --jobs 2)
ISSUE11_ONE_S = 0.5
ISSUE11_RATE = 500.0
#: issue 10: r-only fits (E and t found, defaults with the onset sensitivity) of copies of
#: sample_curves/pdms_sharp_tip.csv, --jobs 2
TARGET_RATE_R_ONLY = 150.0


def env1() -> dict:
    env = dict(os.environ)
    for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[v] = "1"
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # an installed package has its bytecode
    return env


def wall(cmd, repeat: int) -> tuple[float, subprocess.CompletedProcess]:
    best, last, _ = walls(cmd, repeat)
    return best, last


class Run(NamedTuple):
    """One run of a command: wall time, its result, and over the process and the workers
    it waited for: minor page faults, system time and CPU time (user + system) [s]."""

    wall: float
    result: subprocess.CompletedProcess
    faults: int
    system: float
    cpu: float


def counted_run(cmd, extra_env=None, cwd=None) -> Run:
    """One run of `cmd` (:func:`env1`'s environment with `extra_env` added), counted."""
    import resource

    env = env1() | dict(extra_env or {})
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, cwd=cwd)
    wall_s = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({res.returncode}):\n"
                         f"{res.stderr[-2000:]}")
    system = after.ru_stime - before.ru_stime
    return Run(wall_s, res, after.ru_minflt - before.ru_minflt, system,
               after.ru_utime - before.ru_utime + system)


def walls(cmd, repeat: int) -> tuple[float, subprocess.CompletedProcess, list[float]]:
    """(best, last result, every run's wall time) of `repeat` runs of `cmd`."""
    times, last = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        last = subprocess.run(cmd, capture_output=True, text=True, env=env1(), check=False)
        times.append(time.perf_counter() - t0)
        if last.returncode not in (0, 1):
            raise SystemExit(f"{' '.join(map(str, cmd))} failed ({last.returncode}):\n"
                             f"{last.stderr[-2000:]}")
    return min(times), last, times


def scene(tau: float = TAU):
    """The pdms_sharp_tip scene at `tau`: (its force model F(δ) [N], t [N/m]); the shipped
    table's force, extended beyond its deepest δ/r as δ^1.5 (the cantilever solver brackets
    beyond the curve's depth)."""
    from afmfit import reference
    from afmfit.forcetable import load_table

    tab = load_table()
    t = tau * R * float(reference.reduced_modulus(E, NU))
    dm = float(tab.delta[-1]) * R

    def model(d):
        d = np.asarray(d, dtype=float)
        f = tab.force(np.minimum(d, dm), R, E, t, NU)
        return np.where(d > dm, f * (np.maximum(d, dm) / dm) ** 1.5, f)

    return model, t


def scene_curve(model, seed, noise_N: float = NOISE, retract: bool = True):
    """One curve of the scene (a DataFrame of :func:`afmfit.synthetic.synth_curve`)."""
    from afmfit import synthetic

    return synthetic.synth_curve(model, k=K, contact_m=2 * R, approach_range_m=1.5 * DMAX * R,
                                 delta_max_m=DMAX * R, n_points=NPTS, noise_N=noise_N,
                                 offset_N=5 * NOISE, seed=seed, retract=retract)


def write_scene_csv(df, path: Path) -> None:
    from afmfit import synthetic

    synthetic.write_curve_csv(df, path, {"tip radius": R, "poisson ratio": NU})


def make_sim(outdir: Path, n: int) -> float:
    """Write n simulated curves; returns t [N/m]."""
    model, t = scene()
    for i in range(n):
        write_scene_csv(scene_curve(model, 1000 + i), outdir / f"sim_{i:04d}.csv")
    return t


def best_of(fn, repeat: int) -> float:
    fn()
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def in_process(files, settings_kw, repeat) -> float:
    """Seconds per curve of afmfit.batch.fit_one in this process (curves already loaded)."""
    return in_process_pair(files, settings_kw, repeat)[0]


def in_process_pair(files, settings_kw, repeat, n_min: int = 1) -> tuple[float, float]:
    """Seconds per curve in this process (curves already loaded, repeated to at least
    `n_min`): each curve alone (:func:`afmfit.batch.fit_one`, the baseline) and the curves
    together (:func:`afmfit.fitting.many.fit_many`, their fits stacked BATCH_CURVES at a
    time), the two alternating, best of `repeat` each; the rows must be identical."""
    import json

    from afmfit import batch
    from afmfit.curves import load_curves
    from afmfit.fitting import FitSettings, many

    curves = [c for f in files for c in load_curves(str(f))]
    curves = curves * max(1, -(-n_min // len(curves)))
    settings = FitSettings(**settings_kw).with_table()

    def alone():
        return [batch.fit_one(c, settings) for c in curves]

    def together():
        return many.fit_many(curves, settings)

    a, b = alone(), together()
    bad = [r["error"] for r in a if r.get("error")]
    if bad:
        raise SystemExit(f"fit failed: {bad[0]}")
    if json.dumps(a, default=str) != json.dumps(b, default=str):
        raise SystemExit("fit_many's rows differ from fit_one's")
    best = [math.inf, math.inf]
    for _ in range(repeat):
        for i, fn in enumerate((alone, together)):
            t0 = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best[0] / len(curves), best[1] / len(curves)


def costs(repeat: int) -> dict[str, float]:
    from afmfit import fitting
    from afmfit.curves import load_curves, prepare
    from afmfit.forcetable import load_table

    tab = load_table()
    curve = load_curves(str(SAMPLE))[0]
    p = prepare(curve, "approach")
    from afmfit import reference

    t = TAU * R * float(reference.reduced_modulus(E, NU))
    kw = dict(r=R, nu=NU, solve_for=["E"], model=tab.force, model_name="table",
              model_kwargs={"contact": "frictionless"}, t=t, onset="fit",
              delta_max=float(tab.delta[-1]) * (1 - 1e-3) * R)
    out = {}
    out["load_curves of the CSV file (outside fit_curve)"] = best_of(
        lambda: load_curves(str(SAMPLE)), repeat)
    out["prepare approach + retract (outside fit_curve)"] = best_of(
        lambda: (prepare(curve, "approach"), prepare(curve, "retract")), repeat)
    out["full (Jacobian interval, onset sensitivity)"] = best_of(
        lambda: fitting.fit_curve(p, **kw), repeat)
    out["without onset sensitivity"] = best_of(
        lambda: fitting.fit_curve(p, sensitivity_shifts=(), **kw), repeat)
    real = fitting.modelfit._final_jacobian
    try:
        fitting.modelfit._final_jacobian = lambda prob, theta, lb, ub: np.eye(prob.z.size,
                                                                              theta.size)
        out["without Jacobian interval (stubbed)"] = best_of(
            lambda: fitting.fit_curve(p, **kw), repeat)
        out["without both"] = best_of(
            lambda: fitting.fit_curve(p, sensitivity_shifts=(), **kw), repeat)
    finally:
        fitting.modelfit._final_jacobian = real
    out["profile interval instead (with sensitivity)"] = best_of(
        lambda: fitting.fit_curve(p, interval="profile", **kw), repeat)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-sim", type=int, default=1000, help="simulated curves (issue: 1000)")
    ap.add_argument("--n-jpk", type=int, default=100, help="copies of the real JPK file")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--batch-repeat", type=int, default=4, help="runs of each batch (best)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "fit_speed.txt"))
    ap.add_argument("--skip-batches", action="store_true", help="only parts 1 and 3")
    ap.add_argument("--n-ronly", type=int, default=500,
                    help="copies of the PDMS sample for the r-only case (issue 10: 500)")
    ap.add_argument("--only-ronly", action="store_true", help="only part 4 (r only)")
    args = ap.parse_args(argv)
    lines: list[str] = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    say(f"afmfit fit speed ({os.cpu_count()} cores, load average {load:.2f} at start, "
        "OMP_NUM_THREADS=1)")
    say()
    if args.only_ronly:
        r_only(args, say)
        return _write(args, lines)
    imp, _ = wall([sys.executable, "-c", "import numpy, scipy.optimize, scipy.special"],
                  args.repeat)
    one, res = wall([AFMFIT, "fit", str(SAMPLE), "--r", "50e-9", "--t", "4.333e-3"],
                    args.repeat)
    say(f"1. one CSV curve, whole process (best of {args.repeat})")
    say(f"   afmfit fit sample_curves/pdms_sharp_tip.csv --r 50e-9 --t 4.333e-3: {one:.2f} s "
        f"(target <= {TARGET_ONE_S:.1f} s: {'met' if one <= TARGET_ONE_S else 'MISSED'}; "
        f"issue 11: <= {ISSUE11_ONE_S:.1f} s: {'met' if one <= ISSUE11_ONE_S else 'MISSED'})")
    say(f"   for scale: python -c 'import numpy, scipy.optimize, scipy.special': {imp:.2f} s")
    e_line = next((ln for ln in res.stdout.splitlines() if "E =" in ln), "").strip()
    say(f"   result: {e_line}")
    say()

    if not args.skip_batches:
        with tempfile.TemporaryDirectory(prefix="afmfit_speed_") as tmp:
            tmp = Path(tmp)
            sim, jpk = tmp / "sim", tmp / "jpk"
            sim.mkdir()
            jpk.mkdir()
            t0 = time.perf_counter()
            t = make_sim(sim, args.n_sim)
            gen = time.perf_counter() - t0
            for i in range(args.n_jpk):
                shutil.copy(JPK, jpk / f"spot3_{i:03d}.jpk-force")
            say(f"2. batches, whole process, --jobs {args.jobs} (best of {args.batch_repeat}; "
                f"{args.n_sim} simulated curves written in {gen:.1f} s)")
            base = [AFMFIT, "fit", str(sim), "--r", repr(R), "--t", repr(t), "--jobs",
                    str(args.jobs), "--json", "--quiet"]
            variants = (("onset sensitivity on (default)", [], {}),
                        ("--no-sensitivity", ["--no-sensitivity"], {}),
                        ("defaults, glibc's malloc thresholds (afmfit.heap off)", [],
                         {"GLIBC_TUNABLES": ""}))
            # the variants alternate, round by round, so the VM's states fall on all of them
            runs = {label: [] for label, _, _ in variants}
            for _ in range(args.batch_repeat):
                for label, extra, env in variants:
                    runs[label].append(counted_run(base + extra, env))
            for label, _, _ in variants:
                each = [run.wall for run in runs[label]]
                ws, rs = min(each), runs[label][-1].result
                n_err = rs.stdout.count('"error": "')
                rate = args.n_sim / ws
                faults = sorted(run.faults for run in runs[label])[len(each) // 2]
                sys_s = sorted(run.system for run in runs[label])[len(each) // 2]
                say(f"   {args.n_sim} simulated curves, table model, onset free, Jacobian "
                    f"interval, {label}: {ws:.2f} s = {rate:.1f} curves/s (target >= "
                    f"{TARGET_RATE:.0f}: {'met' if rate >= TARGET_RATE else 'MISSED'}; "
                    f"issue 11: >= {ISSUE11_RATE:.0f}: "
                    f"{'met' if rate >= ISSUE11_RATE else 'MISSED'}); "
                    f"{n_err} errors; every run: {', '.join(f'{w:.2f}' for w in each)} s; "
                    f"median {faults} minor page faults, {sys_s:.2f} s system time")
            wj, rj = wall([AFMFIT, "fit", str(jpk), "--r", "5e-6", "--t", "0", "--jobs",
                           str(args.jobs), "--json", "--quiet"], args.batch_repeat)
            n_err = rj.stdout.count('"error": "')
            say(f"   {args.n_jpk} copies of the JPK spot3 curve, Sneddon (t = 0): {wj:.2f} s = "
                f"{args.n_jpk / wj:.1f} curves/s; {n_err} errors")
            from afmfit.fitting.many import BATCH_CURVES

            say("   in-process, one core, no start-up (best of "
                f"{args.repeat}): each curve alone (batch.fit_one) -> the curves together "
                f"(fit_many, fits and re-fits stacked {BATCH_CURVES} curves at a time; the "
                "same rows)")
            files = sorted(sim.glob("*.csv"))[:32]
            s_tab, m_tab = in_process_pair(files, {"r": R, "t": t}, args.repeat)
            say(f"     table model ({len(files)} simulated curves): {1e3 * s_tab:.1f} -> "
                f"{1e3 * m_tab:.1f} ms/curve ({s_tab / m_tab:.2f}x) = {1 / m_tab:.1f} "
                "curves/s per core")
            s_jpk, m_jpk = in_process_pair([JPK], {"r": 5e-6, "t": 0.0}, args.repeat, 32)
            say(f"     Sneddon, JPK spot3 (32 copies): {1e3 * s_jpk:.1f} -> {1e3 * m_jpk:.1f} "
                f"ms/curve ({s_jpk / m_jpk:.2f}x) = {1 / m_jpk:.1f} curves/s per core")
        say()

    say("3. inside fitting.fit_curve, table model, pdms_sharp_tip.csv, onset free (best of "
        f"{args.repeat}, in-process)")
    c = costs(args.repeat)
    full = c["full (Jacobian interval, onset sensitivity)"]
    for k_, v in c.items():
        say(f"   {k_:48s} {1e3 * v:8.1f} ms")
    say(f"   => cost of the onset sensitivity: {1e3 * (full - c['without onset sensitivity']):.1f}"
        f" ms; of the Jacobian interval: "
        f"{1e3 * (full - c['without Jacobian interval (stubbed)']):.1f} ms; of a profile "
        f"interval: {1e3 * (c['profile interval instead (with sensitivity)'] - full):.1f} ms "
        "more than the Jacobian one")
    say()
    r_only(args, say)
    return _write(args, lines)


def _write(args, lines) -> int:
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text("\n".join(lines) + "\n")
        print(f"(written to {args.out})")
    return 0


def r_only(args, say) -> None:
    """Part 4 (issue 10): r only, E and t found, on copies of the PDMS sample."""
    with tempfile.TemporaryDirectory(prefix="afmfit_speed_r_") as tmp:
        tmp = Path(tmp)
        for i in range(args.n_ronly):
            shutil.copy(SAMPLE, tmp / f"pdms_{i:04d}.csv")
        say(f"4. r only (E and t found), defaults, {args.n_ronly} copies of "
            f"sample_curves/pdms_sharp_tip.csv, whole process, --jobs {args.jobs} (best of "
            f"{args.batch_repeat})")
        base = [AFMFIT, "fit", str(tmp), "--r", "50e-9", "--jobs", str(args.jobs), "--json",
                "--quiet"]
        for label, extra, target in (("onset sensitivity on (default)", [],
                                      TARGET_RATE_R_ONLY),
                                     ("--no-sensitivity", ["--no-sensitivity"], None)):
            ws, rs, each = walls(base + extra, args.batch_repeat)
            n_err = rs.stdout.count('"error": "')
            rate = args.n_ronly / ws
            tgt = "" if target is None else (f" (target >= {target:.0f}: "
                                             f"{'met' if rate >= target else 'MISSED'})")
            say(f"   {label}: {ws:.2f} s = {rate:.1f} curves/s{tgt}; {n_err} errors; every "
                f"run: {', '.join(f'{w:.2f}' for w in each)} s")
        s1, m1 = in_process_pair([SAMPLE], {"r": R, "sensitivity": True}, args.repeat, 32)
        s0, m0 = in_process_pair([SAMPLE], {"r": R, "sensitivity": False}, args.repeat, 32)
        say(f"   in-process, one core, 32 copies: each alone (batch.fit_one) {1e3 * s1:.1f} "
            f"ms/curve with the onset sensitivity, {1e3 * s0:.1f} ms/curve without; "
            f"together (fit_many, the same rows) {1e3 * m1:.1f} ms/curve ({s1 / m1:.2f}x) "
            f"with it, {1e3 * m0:.1f} ms/curve without")
        calls, rows = refit_calls()
        say(f"   batched onset re-fits of the sample (load-independent): {calls} model calls "
            f"(passes), {rows} problem evaluations")
    say()
    steps = (("engine before 2026-12-22 (no step cap, grid whenever the quick fit is not "
              "'good')", dict()),
             ("+ the exact grid check of Hertz/Sneddon quick fits",
              dict(amplitude_check=True)),
             ("+ one fit's steps capped at 1 in theta (today's defaults)",
              dict(step_cap=True, amplitude_check=True)))
    say("5. the engine changes of 2026-12-22 against the engine before them, same run "
        "(engine_before)")
    say("   model calls of whole fits (load-independent): every curve of sample_curves/ and "
        "tests/data, r = 10 um, E and t found, defaults")
    base = None
    for label, kw in steps:
        with engine_before(**kw):
            n_curves, got = model_calls()
        base = base or got
        say(f"   {label}:")
        say(f"      single-fit calls {got['single']:5d} ({got['single'] / base['single']:.2f}x)"
            f", batched {got['batched']:4d}, grids run {got['grids']:3d}, over {n_curves} "
            "curves")
    by = sorted(got["by stage"].items(), key=lambda kv: -kv[1])
    say("      by stage (today): " + ", ".join(f"{k.strip('_')} {v}" for k, v in by))
    say(f"   in-process ms/curve (batch.fit_one, best of {args.repeat}), before -> today:")
    for label, files, kw in (("PDMS sample, r only (E and t found)", [SAMPLE], {"r": R}),
                             ("JPK spot3, r = 10 um, t = 0 (Sneddon)", [JPK],
                              {"r": 10e-6, "t": 0.0})):
        with engine_before():
            old = in_process(files, kw, args.repeat)
        new = in_process(files, kw, args.repeat)
        say(f"      {label}: {1e3 * old:.1f} -> {1e3 * new:.1f} ms ({old / new:.2f}x faster)")


@contextmanager
def engine_before(step_cap: bool = False, amplitude_check: bool = False):
    """The fit engine as it was before 2026-12-22, the baseline of parts 4 and 5: one fit's
    Gauss-Newton steps uncapped (``engine.SINGLE_MAX_STEP = None``) unless `step_cap`, and
    no exact grid check of amplitude models (the grid runs whenever the quick fit is not
    "good") unless `amplitude_check`."""
    from afmfit.fitting import engine, modelfit

    saved = engine.SINGLE_MAX_STEP, modelfit.grid_cannot_improve
    if not step_cap:
        engine.SINGLE_MAX_STEP = None
    if not amplitude_check:
        modelfit.grid_cannot_improve = lambda *a, **k: False
    try:
        yield
    finally:
        engine.SINGLE_MAX_STEP, modelfit.grid_cannot_improve = saved


def model_calls() -> tuple[int, dict]:
    """(curves, {single, batched, grids}): model calls of one-problem Gauss-Newton fits and of
    batched ones (grids, onset re-fits), and grids of starting contact points run, fitting
    every curve of sample_curves/ and tests/data with r = 10 um (E and t found)."""
    import traceback
    import warnings

    from afmfit import batch
    from afmfit.fitting import FitSettings, engine, modelfit, pipeline, refits, row, start

    count = {"single": 0, "batched": 0, "grids": 0, "by stage": {}}
    real_gn, real_start = engine.gauss_newton, modelfit._start_steps
    real_single = engine.gauss_newton_single
    stages = {n for mod in (pipeline, row) for n in dir(mod) if n.startswith("_")}

    def paused_chain() -> list[str]:
        # fit_many solves the requests of a curve's steps while they are paused: the stage
        # is then the innermost of the suspended generators (one curve: fit_one)
        frame = sys._getframe()
        while frame is not None and frame.f_code.co_name != "fit_many":
            frame = frame.f_back
        names: list[str] = []
        for gen in (frame.f_locals.get("steps") or {}).values() if frame else ():
            while gen is not None and hasattr(gen, "gi_code"):
                names.append(gen.gi_code.co_name)
                gen = gen.gi_yieldfrom
        return names

    def stage_now() -> str:
        for f in reversed(traceback.extract_stack()):
            if f.name == "held_refits_many":
                return "_sensitivity"
            if f.name in stages:
                return f.name
        return next((n for n in reversed(paused_chain()) if n in stages), "other")

    def counted(evaluate, theta0, *args):
        key = "single" if np.shape(theta0)[0] == 1 else "batched"
        where = stage_now()

        def ev(th, act):
            count[key] += 1
            count["by stage"][where] = count["by stage"].get(where, 0) + 1
            return evaluate(th, act)
        return real_gn(ev, theta0, *args)

    def counted_single(normal, *args):
        where = stage_now()

        def nm(th):
            count["single"] += 1
            count["by stage"][where] = count["by stage"].get(where, 0) + 1
            return normal(th)
        return real_single(nm, *args)

    def grid(*args, **kw):
        count["grids"] += 1
        return (yield from real_start(*args, **kw))

    patched = [(engine, "gauss_newton", counted), (start, "gauss_newton", counted),
               (refits, "gauss_newton", counted), (modelfit, "_start_steps", grid),
               (engine, "gauss_newton_single", counted_single)]
    originals = [(m, n, getattr(m, n)) for m, n, _ in patched]
    for m, n, f in patched:
        setattr(m, n, f)
    settings = FitSettings(r=10e-6).with_table()
    n = 0
    try:
        files = sorted((ROOT / "sample_curves").glob("*.csv")) + sorted(
            p for p in (ROOT / "tests" / "data").iterdir()
            if not p.name.startswith(("LICENSE", "README")))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for path in files:
                curves, _err = batch.load_file(str(path))
                for c in curves:
                    batch.fit_one(c, settings)
                    n += 1
    finally:
        for m, name, f in originals:
            setattr(m, name, f)
    return n, count


def refit_calls() -> tuple[int, int]:
    """(model calls, problem evaluations) of the batched onset re-fits of one r-only fit
    of the PDMS sample: what the re-fits cost, whatever the machine's load."""
    from afmfit import batch
    from afmfit.curves import load_curves
    from afmfit.fitting import FitSettings, refits

    calls, rows = [0], [0]
    real = refits.gauss_newton

    def counted(evaluate, *args):
        def ev(th, act):
            calls[0] += 1
            rows[0] += int(np.asarray(th).shape[0])
            return evaluate(th, act)
        return real(ev, *args)

    refits.gauss_newton = counted
    try:
        batch.fit_one(load_curves(str(SAMPLE))[0], FitSettings(r=R).with_table())
    finally:
        refits.gauss_newton = real
    return calls[0], rows[0]


if __name__ == "__main__":
    sys.exit(main())
