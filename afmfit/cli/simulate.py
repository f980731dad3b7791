"""``afmfit simulate``: the force-depth curve of a scene, and a synthetic raw curve of it.

Module level imports only click and json; the library is imported inside the command.
"""

from __future__ import annotations

import json

import click

from afmfit.errors import friendly_errors


def parse_fractions(text: str | None, name: str) -> list[float] | None:
    """'0.01,0.1,0.25' -> [0.01, 0.1, 0.25]; one clear error otherwise."""
    from afmfit.errors import InputError

    if text is None:
        return None
    try:
        vals = [float(x) for x in text.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{name} takes comma-separated numbers (fractions of r), "
                         f"e.g. 0.01,0.1,0.25; got {text!r}") from None
    if not vals or any(v < 0 or v != v for v in vals):
        raise InputError(f"{name} needs depths >= 0 as fractions of r; got {text!r}")
    return vals



@click.command("simulate", context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--r", "r", type=float, required=True, help="tip radius (m)")
@click.option("--E", "E", type=float, required=True, help="Young's modulus (Pa)")
@click.option("--nu", type=float, default=0.5, show_default=True, help="Poisson's ratio")
@click.option("--t", "t", type=float, default=0.0, show_default=True,
              help="surface tension (N/m)")
@click.option("--delta-max", type=float, default=0.25, show_default=True,
              help="deepest indentation, as a fraction of r")
@click.option("--delta-min", type=float, default=None,
              help="shallowest indentation, fraction of r (default delta-max/n)")
@click.option("--n", "n_depths", type=int, default=50, show_default=True,
              help="number of depths between delta-min and delta-max")
@click.option("--deltas", type=str, default=None,
              help="explicit depths, comma-separated fractions of r (overrides the range)")
@click.option("--accuracy", type=float, default=1e-3, show_default=True,
              help="wanted relative accuracy of the force")
@click.option("--contact", type=click.Choice(["frictionless", "bonded"]),
              default="frictionless", show_default=True)
@click.option("--surface", type=click.Choice(["auto", "linear", "exact"]), default="auto",
              show_default=True, help="surface-area model for the FEM")
@click.option("--model", type=click.Choice(["auto", "analytic", "fem", "table"]), default="auto",
              show_default=True)
@click.option("--table", "table_path", type=click.Path(), default=None,
              help="force table for --model table (default: the shipped one)")
@click.option("--sample-radius", type=float, default=None, help="finite sample radius (m)")
@click.option("--sample-thickness", type=float, default=None, help="finite sample thickness (m)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object (SI units)")
@click.option("--w", "w", type=float, default=None,
              help="work of adhesion (J/m^2): the adhesive (JKR-type) curve, both branches, "
                   "parameterised by the contact radius (--n points), with the pull-off "
                   "forces; frictionless, linearised tension or the exact surface area as the "
                   "planner decides from w/t (--surface linear|exact to force it)")
@click.option("--raw", "raw_path", type=click.Path(dir_okay=False), default=None,
              help="also write a raw force-distance CSV (height, force, segment) of this scene")
@click.option("--k", "k", type=float, default=0.1, show_default=True,
              help="--raw: cantilever spring constant (N/m)")
@click.option("--noise", type=float, default=0.0, show_default=True,
              help="--raw: Gaussian force noise, standard deviation (N)")
@click.option("--tilt", type=float, default=0.0, show_default=True,
              help="--raw: baseline tilt (N per m of height)")
@click.option("--onset", type=float, default=0.0, show_default=True,
              help="--raw: tip position at first contact (m)")
@click.option("--approach", type=float, default=None,
              help="--raw: travel before contact (m; default 2 delta-max)")
@click.option("--n-points", type=int, default=1000, show_default=True,
              help="--raw: points per segment")
@click.option("--seed", type=int, default=0, show_default=True, help="--raw: noise seed")
@friendly_errors
def simulate(r, E, nu, t, delta_max, delta_min, n_depths, deltas, accuracy, contact, surface,
             model, table_path, sample_radius, sample_thickness, as_json, w, raw_path, k, noise,
             tilt, onset, approach, n_points, seed):
    """Force-depth curve F(delta) of a scene, by the cheapest model meeting the accuracy.

    With --raw, also writes a synthetic raw AFM curve of the scene (for planning experiments
    and round-trip tests): the cantilever equilibrium is solved at uniformly spaced heights.
    """
    from afmfit import api
    from afmfit.errors import InputError

    fr = parse_fractions(deltas, "--deltas")
    if not (delta_max > 0):
        raise InputError("--delta-max must be > 0 (a fraction of r)")
    if w is not None:
        _simulate_adhesive(r, E, nu, t, delta_max, n_depths, accuracy, contact, surface, model,
                           sample_radius, sample_thickness, as_json, w, k,
                           fr is not None or raw_path is not None or delta_min is not None)
        return
    sim = api.simulate(r, E, nu=nu, t=t, deltas=None if fr is None else [x * r for x in fr],
                       delta_max=delta_max * r,
                       delta_min=None if delta_min is None else delta_min * r, n=n_depths,
                       accuracy=accuracy, contact=contact, surface=surface, model=model,
                       table=table_path, sample_radius=sample_radius,
                       sample_thickness=sample_thickness)
    scene = sim.scene
    if raw_path is not None:
        _write_raw(scene, raw_path, model, table_path, k, noise, tilt, onset, approach,
                   n_points, seed)
    if as_json:
        click.echo(json.dumps(sim.to_dict(), allow_nan=False, default=_json_default))
        return
    click.echo(f"scene: r = {r * 1e9:.4g} nm, E = {E / 1e3:.4g} kPa, nu = {nu:g}, "
               f"t = {t:.4g} N/m, tau = t/(r E*) = {scene.tau:.4g}, contact {contact}, "
               f"accuracy {accuracy:g}")
    _echo_plan(sim)
    out = sim.to_dict()
    click.echo(f"{'delta/r':>10} {'delta (nm)':>12} {'F (nN)':>14} {'F/F_Hertz':>10}")
    for dr, dm, f, q in zip(out["delta_over_r"], out["delta_m"], out["force_N"],
                            out["force_over_hertz"], strict=True):
        click.echo(f"{dr:10.4g} {dm * 1e9:12.4g} {f * 1e9:14.6g} "
                   f"{q if q is None else format(q, '10.4f')}")
    click.echo(f"time: {sim.timings.get('total_s', float('nan')):.2f} s")


def _echo_plan(sim) -> None:
    """The planner's choice, its reasons and the warnings of a simulation."""
    click.echo(f"plan: {sim.plan.model} (estimated error {sim.plan.error_estimate:.2g})")
    for reason in sim.plan.reasons:
        click.echo(f"  - {reason}")
    for w in sim.warnings:
        click.echo(f"warning: {w}")


def _simulate_adhesive(r, E, nu, t, delta_max, n, accuracy, contact, surface, model,
                       sample_radius, sample_thickness, as_json, w, k, depth_options):
    from afmfit import api
    from afmfit.errors import InputError

    if depth_options:
        raise InputError("--w: the adhesive curve is parameterised by the contact radius; "
                         "--deltas, --delta-min and --raw do not apply (use --delta-max, --n)")
    sim = api.simulate(r, E, nu=nu, t=t, delta_max=delta_max * r, n=n, accuracy=accuracy,
                       contact=contact, surface=surface, model=model,
                       sample_radius=sample_radius, sample_thickness=sample_thickness, w=w,
                       k=k)
    scene = sim.scene
    if as_json:
        click.echo(json.dumps(sim.to_dict(), allow_nan=False, default=_json_default))
        return
    out = sim.to_dict()
    ad = out["adhesion"]
    click.echo(f"scene: r = {r * 1e9:.4g} nm, E = {E / 1e3:.4g} kPa, nu = {nu:g}, "
               f"t = {t:.4g} N/m, tau = {scene.tau:.4g}, w = {w:.4g} J/m^2, {contact}")
    _echo_plan(sim)
    click.echo(f"pull-off (force control): {out['pull_off_N'] * 1e9:.6g} nN at a = "
               f"{ad['pull_off_contact_radius_m'] * 1e9:.4g} nm (JKR -3/2 pi w r = "
               f"{ad['jkr_pull_off_N'] * 1e9:.6g} nN)")
    click.echo(f"jump under displacement control: {out['pull_off_displacement_N'] * 1e9:.6g} nN"
               f" at a = {ad['pull_off_displacement_contact_radius_m'] * 1e9:.4g} nm")
    click.echo(f"jump-off with a cantilever of k = {k:g} N/m: {ad['jump_off_N'] * 1e9:.6g} nN")
    click.echo(f"Tabor parameter mu = {ad['tabor_mu']:.3g} (z0 = {ad['tabor_z0_m'] * 1e9:.2g} nm), "
               f"Maugis lambda = {ad['maugis_lambda']:.3g}: Maugis-Dugdale pull-off at t = 0 "
               f"{ad['maugis_pull_off_N'] * 1e9:.6g} nN")
    click.echo(f"{'a (nm)':>10} {'delta (nm)':>12} {'F (nN)':>14} {'branch':>9}")
    for a, dm, f, b in zip(out["contact_radius_m"], out["delta_m"], out["force_N"],
                           out["branch"], strict=True):
        click.echo(f"{a * 1e9:10.4g} {dm * 1e9:12.4g} {f * 1e9:14.6g} {b:>9}")
    click.echo(f"time: {sim.timings.get('total_s', float('nan')):.2f} s")


def _write_raw(scene, path, model, table_path, k, noise, tilt, onset, approach, n_points, seed):
    """Synthetic raw curve of the scene: F(delta) on a fine grid, interpolated (monotone)."""
    import numpy as np
    from scipy.interpolate import PchipInterpolator

    from afmfit.simulation import simulate as run
    from afmfit.synthetic import synth_curve, write_curve_csv

    dmax = scene.delta_max
    grid = dmax * np.geomspace(1e-3, 1.0, 120)
    sim = run(scene, grid, model=model, table=table_path)
    interp = PchipInterpolator(np.r_[0.0, grid], np.r_[0.0, sim.force_N])

    def force(delta):
        return interp(np.clip(delta, 0.0, dmax))

    df = synth_curve(force, k=k, contact_m=onset, approach_range_m=approach or 2 * dmax,
                     delta_max_m=dmax, n_points=n_points, noise_N=noise, tilt_N_per_m=tilt,
                     seed=seed)
    meta = {"spring constant": (k, "N/m"), "tip radius": (scene.r, "m"),
            "true E": (scene.E, "Pa"), "true t": (scene.t, "N/m"), "true nu": scene.nu,
            "contact condition": scene.contact, "model": sim.plan.model}
    write_curve_csv(df, path, meta)
    click.echo(f"wrote raw curve {path} ({sim.plan.model} model)", err=True)


def _json_default(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o)}")


