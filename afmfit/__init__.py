"""afmfit: AFM force curves of soft solids with a spherical tip, with the solid's surface tension.

The Python API (SI units everywhere: m, N, Pa, N/m; names and keys are the CLI's)::

    import afmfit
    curves = afmfit.load("curve.jpk-force")                 # list of Curve
    res = afmfit.fit("curve.csv", r=50e-9, t=4.333e-3)      # FitResults
    res[0].E_Pa, res.to_dataframe()                         # the columns of `fit --out`
    afmfit.report(res, "report.pdf")
    sim = afmfit.simulate(r=50e-9, E=130e3, t=4.333e-3)     # F(delta) by the planner's model
    table = afmfit.ForceTable.default()

The user guide is docs/user-guide.md. Importing afmfit is light: the functions import numpy,
scipy, h5py, pandas and matplotlib when first called.
"""

__version__ = "0.2.0"

__all__ = [
    "AfmfitError",
    "CurveResult",
    "FitResults",
    "ForceTable",
    "InputError",
    "OutOfRangeError",
    "TableError",
    "__version__",
    "build_table",
    "fit",
    "iter_fit",
    "load",
    "report",
    "simulate",
]

_LAZY = {
    "fit": "api", "iter_fit": "api", "load": "api", "report": "api", "simulate": "api",
    "build_table": "api",
    "CurveResult": "api", "FitResults": "api", "ForceTable": "forcetable",
    "AfmfitError": "errors", "InputError": "errors", "OutOfRangeError": "errors",
    "TableError": "errors",
}


def __getattr__(name):
    # lazy, so that `afmfit --help` and `import afmfit` do not pay for numpy and friends
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'afmfit' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
