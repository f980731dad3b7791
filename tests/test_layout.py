"""The package's shape (issue 12, "Done when"), read from the source with `ast`.

- no module over MAX_MODULE_LINES lines, no function over MAX_FUNCTION_LINES lines from its
  ``def`` to its end (decorators and the docstring not counted; a function whose lines are
  at least half literal tables of numbers is excepted);
- every module's docstring has a first line that says what the module is;
- imports flow one way, down the layers of LAYERS (imports inside functions count too);
- ``afmfit.fitting`` and the ``fit`` command path never reach scikit-fem.

Today's offenders are in KNOWN_OFFENDERS, keyed by the dotted module name and what offends
(a function's qualified name, ``<module>`` for length, ``<docstring>``, ``import X``). The
set can only shrink: a new offender fails, and so does an entry that no longer offends.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "afmfit"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80

#: layers, top to bottom; a module imports its own layer or lower ones. Keys are dotted
#: names matched as prefixes at a dot ("afmfit.cli" covers a cli.py and a cli/ package).
LAYERS = {
    "afmfit.cli": 5, "afmfit.__main__": 5,
    "afmfit.api": 4, "afmfit.batch": 4, "afmfit.fitting": 4, "afmfit.reporting": 4,
    "afmfit.distributed": 4,
    "afmfit.forcetable": 3, "afmfit.scene": 3,
    "afmfit.curves": 3, "afmfit.simulation": 3, "afmfit.synthetic": 3,
    "afmfit.fem": 2,
    "afmfit.reference": 1, "afmfit.reference_adhesion": 1, "afmfit.reference_powerlaw": 1,
    "afmfit.tip": 1,
    # support: importable from everywhere; the root only for __version__ (it is a lazy facade)
    "afmfit": 0, "afmfit.errors": 0, "afmfit.atomic": 0, "afmfit.parallel": 0,
    "afmfit.journal": 0, "afmfit.dask_client": 0, "afmfit.heap": 0,
}
#: must never be imported, even transitively, by the fitting package and the fit path
NO_FEM = ("skfem", "afmfit.fem", "afmfit.simulation")
#: the command line's entry and the fit command's module (those that exist): what they import
#: at import time must not reach NO_FEM
FIT_COMMAND = ("afmfit.cli", "afmfit.cli.fit")
#: the fit engine (packages: with their modules): everything it imports, inside functions
#: too, must not reach NO_FEM
FIT_ENGINE = ("afmfit.fitting", "afmfit.batch")
#: the only modules that may import matplotlib; importing afmfit.reporting must not reach them
DRAWING = ("afmfit.reporting.canvas", "afmfit.reporting.summary", "afmfit.reporting.curve",
           "afmfit.reporting.appendix",
           "afmfit.reporting.batch_pages", "afmfit.reporting.writer")

KNOWN_OFFENDERS: set[tuple[str, str]] = set()  # empty since issue 12: keep it so


# ---------------------------------------------------------------------------------------
# reading the package
# ---------------------------------------------------------------------------------------
def _name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def _modules() -> dict[str, Path]:
    return {_name(p): p for p in sorted(PKG.rglob("*.py"))}


@cache
def _tree(module: str) -> ast.Module:
    path = _modules()[module]
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _functions(module: str):
    """(qualified name, node) of every function and method, nested ones included."""
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                out.append((prefix + child.name, child))
                visit(child, prefix + child.name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(_tree(module), "")
    return out


def _code_lines(fn) -> set[int]:
    """Lines of `fn` from its ``def`` to its end, without its docstring."""
    lines = set(range(fn.lineno, fn.end_lineno + 1))
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        lines -= set(range(body[0].lineno, body[0].end_lineno + 1))
    return lines


def _number_table(node) -> bool:
    """True for a literal list/tuple/set/dict whose leaves are constants, mostly numbers."""
    leaves = []

    def collect(n) -> bool:
        if isinstance(n, ast.List | ast.Tuple | ast.Set):
            return all(collect(e) for e in n.elts)
        if isinstance(n, ast.Dict):
            return all(k is not None and collect(k) for k in n.keys) and \
                all(collect(v) for v in n.values)
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, ast.USub | ast.UAdd):
            return collect(n.operand)
        if isinstance(n, ast.Constant):
            leaves.append(n.value)
            return True
        return False

    if not isinstance(node, ast.List | ast.Tuple | ast.Set | ast.Dict) or not collect(node):
        return False
    numbers = sum(isinstance(v, int | float | complex) and not isinstance(v, bool)
                  for v in leaves)
    return numbers >= 4 and numbers >= len(leaves) / 2


def _is_table_function(fn) -> bool:
    """A function whose code lines are at least half literal tables of numbers."""
    table: set[int] = set()
    for node in ast.walk(fn):
        if _number_table(node):
            table |= set(range(node.lineno, node.end_lineno + 1))
    code = _code_lines(fn)
    return len(table & code) >= 0.5 * len(code)


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    is_pkg = _modules()[module].name == "__init__.py"
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str, top_level_only: bool = False) -> set[str]:
    """Dotted names `module` imports (afmfit modules as modules, third-party by name);
    inside functions too unless `top_level_only`; ``importlib.import_module("literal")``."""
    mods = _modules()
    out: set[str] = set()
    nodes = (_tree(module).body if top_level_only else ast.walk(_tree(module)))
    for node in nodes:
        nodes_in = [node]
        if top_level_only and isinstance(node, ast.If | ast.Try):
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                continue
            nodes_in = [n for n in ast.walk(node)
                        if not isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]
        for n in nodes_in:
            if isinstance(n, ast.Import):
                out |= {a.name for a in n.names}
            elif isinstance(n, ast.ImportFrom):
                target = _resolve(module, n)
                for a in n.names:
                    sub = f"{target}.{a.name}"
                    out.add(sub if sub in mods else target)
            elif isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) \
                    and n.func.attr == "import_module" and n.args \
                    and isinstance(n.args[0], ast.Constant) and isinstance(n.args[0].value, str):
                out.add(n.args[0].value)
    out.discard(module)
    return out


def _with_parents(name: str) -> set[str]:
    """Importing a.b.c runs a, a.b and a.b.c."""
    parts = name.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts) + 1)}


def _under(*prefixes: str) -> list[str]:
    """The modules named `prefixes` or inside them."""
    return [m for m in _modules() if any(m == p or m.startswith(p + ".") for p in prefixes)]


def _closure(starts, top_level_only: bool) -> set[str]:
    """Every module importing `starts` runs (parents included), as dotted names."""
    mods = _modules()
    seen: set[str] = set()
    todo = list(starts)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        if m not in mods:
            continue
        for imp in _imports(m, top_level_only):
            todo += [x for x in _with_parents(imp) if x not in seen]
    return seen


def _layer(module: str) -> int | None:
    best = None
    for key in LAYERS:
        if (module == key or module.startswith(key + ".")) and \
                (best is None or len(key) > len(best)):
            best = key
    return None if best is None else LAYERS[best]


# ---------------------------------------------------------------------------------------
# the rules
# ---------------------------------------------------------------------------------------
def _size_offenders() -> set[tuple[str, str]]:
    out = set()
    for module, path in _modules().items():
        if len(path.read_text(encoding="utf-8").splitlines()) > MAX_MODULE_LINES:
            out.add((module, "<module>"))
        for qual, fn in _functions(module):
            if len(_code_lines(fn)) > MAX_FUNCTION_LINES and not _is_table_function(fn):
                out.add((module, qual))
    return out


_PLACEHOLDER = re.compile(r"^\W*(todo|fixme|xxx|tbd|placeholder|docstring|module|"
                          r"package|description)\b\W*", re.IGNORECASE)


def _bad_first_line(first: str, module: str) -> bool:
    """True when a docstring's first line is missing, a placeholder, or just the name."""
    words = re.findall(r"\w+", first)
    return len(words) < 3 or bool(_PLACEHOLDER.match(first)) or \
        first.strip(" .`").lower() in (module.lower(), module.rsplit(".", 1)[-1].lower())


def _docstring_offenders() -> set[tuple[str, str]]:
    out = set()
    for module in _modules():
        doc = (ast.get_docstring(_tree(module)) or "").strip()
        if _bad_first_line(doc.splitlines()[0].strip() if doc else "", module):
            out.add((module, "<docstring>"))
    return out


def _import_offenders() -> set[tuple[str, str]]:
    out = set()
    for module in _modules():
        if module == "afmfit":
            continue  # the lazy facade of the whole API
        mine = _layer(module)
        for imp in _imports(module):
            if not imp.startswith("afmfit"):
                continue
            theirs = _layer(imp)
            if imp == "afmfit" or theirs is None or mine is None:
                continue
            if theirs > mine:
                out.add((module, f"import {imp}"))
    return out


def _offenders() -> set[tuple[str, str]]:
    return _size_offenders() | _docstring_offenders() | _import_offenders()


# ---------------------------------------------------------------------------------------
# tests
# ---------------------------------------------------------------------------------------
def test_every_module_has_a_layer():
    missing = sorted(m for m in _modules() if _layer(m) is None)
    assert not missing, f"modules with no layer (add them to LAYERS): {missing}"


def test_no_new_offenders():
    new = sorted(_offenders() - KNOWN_OFFENDERS)
    assert not new, ("over the size limits, without a first docstring line, or importing "
                     f"against the layers: {new}")


def test_known_offenders_still_offend():
    fixed = sorted(KNOWN_OFFENDERS - _offenders())
    assert not fixed, f"no longer offending: remove from KNOWN_OFFENDERS: {fixed}"


def _inside(names, prefixes) -> list[str]:
    return sorted(m for m in names if any(m == p or m.startswith(p + ".") for p in prefixes))


def test_fitting_and_batch_never_reach_the_fem():
    bad = _inside(_closure(_under(*FIT_ENGINE), top_level_only=False), NO_FEM)
    assert not bad, f"the fit engine imports {bad}"


def test_fit_command_imports_no_fem():
    starts = [m for m in FIT_COMMAND if m in _modules()]
    assert starts, f"none of {FIT_COMMAND} exists: point FIT_COMMAND at the fit command"
    bad = _inside(_closure(starts, top_level_only=True), NO_FEM)
    assert not bad, f"importing the fit command imports {bad}"


#: what ``afmfit --help`` and ``afmfit fit`` on one CSV curve must not import at run time
#: (the command runs in a subprocess; sys.modules read at exit): the fit needs numpy, click,
#: h5py for the force table and threadpoolctl, no scipy at all
HEAVY_AT_RUN = ("scipy", "pandas", "matplotlib", "tqdm", "afmformats", "skfem", "dask",
                "distributed", "numpy.testing", "unittest")
ROOT = PKG.parent


def _run_and_list_modules(*args: str) -> set[str]:
    """The modules loaded by ``python -m afmfit ARGS``, read when the process exits."""
    import subprocess
    import sys

    code = ("import atexit, runpy, sys\n"
            "atexit.register(lambda: print('MODULES', ' '.join(sorted(sys.modules))))\n"
            f"sys.argv = ['afmfit'] + {list(args)!r}\n"
            "runpy.run_module('afmfit', run_name='__main__')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("MODULES ")]
    assert out.returncode == 0 and line, out.stdout[-2000:] + out.stderr[-2000:]
    return set(line[-1].split()[1:])


def test_help_imports_nothing_heavy():
    """``afmfit --help`` not even numpy; ``fit --help`` lists the registries' names (onset
    methods, force models: numpy) but nothing of scipy and no h5py."""
    mods = _run_and_list_modules("--help")
    bad = sorted(m for m in mods if m.split(".")[0] in ("numpy", "scipy", "h5py"))
    assert not bad, f"afmfit --help imports {bad}"
    mods = _run_and_list_modules("fit", "--help")
    bad = sorted(m for m in mods if m.split(".")[0] in ("scipy", "h5py")
                 or _inside({m}, HEAVY_AT_RUN))
    assert not bad, f"afmfit fit --help imports {bad}"


@pytest.mark.skipif(not (PKG / "data" / "afmfit_default_table.h5").exists(),
                    reason="the shipped force table is missing")
def test_fit_on_a_csv_curve_imports_only_what_it_uses(tmp_path):
    """The default fit (table model, onset fitted, sensitivity on) of one CSV curve."""
    out = tmp_path / "rows.csv"
    mods = _run_and_list_modules("fit", "sample_curves/pdms_sharp_tip.csv", "--r", "50e-9",
                                 "--t", "4.333e-3", "--out", str(out))
    assert out.exists() and "numpy" in mods and "h5py" in mods   # it did fit, with the table
    bad = sorted(m for m in mods if _inside({m}, HEAVY_AT_RUN))
    assert not bad, f"afmfit fit on a CSV curve imports {bad}"


def test_matplotlib_only_in_the_drawing_leaves():
    drawing = sorted(m for m in _modules() if _inside(_imports(m), ("matplotlib",)))
    assert set(drawing) <= set(DRAWING), f"matplotlib imported outside {DRAWING}: {drawing}"
    bad = _inside(_closure(["afmfit.reporting"], top_level_only=True), ("matplotlib",))
    assert not bad, f"importing afmfit.reporting imports {bad}"


# the rules themselves, on small pieces of source
def _fn(src: str):
    return ast.parse(src).body[0]


def test_table_function_detected():
    rows = "\n".join(f"        ({i}.0, {i * 2}.5, -{i}e-3)," for i in range(90))
    table = _fn(f"def coefficients():\n    return [\n{rows}\n    ]\n")
    code = _fn("def long():\n" + "".join(f"    x{i} = {i} + 1\n" for i in range(90)))
    assert len(_code_lines(table)) > MAX_FUNCTION_LINES and _is_table_function(table)
    assert len(_code_lines(code)) > MAX_FUNCTION_LINES and not _is_table_function(code)


def test_docstring_not_counted():
    doc = '    """' + "\n".join(["word"] * 100) + '"""\n'
    fn = _fn("def f():\n" + doc + "    return 1\n")
    assert len(_code_lines(fn)) == 2


@pytest.mark.parametrize("first,bad", [
    ("TODO", True), ("TODO: say what this module does", True), ("Module docstring.", True),
    ("", True), ("afmfit.reporting.rows", True), ("Placeholder for the new reader", True),
    ("The force table: F / F_Sneddon.", False), ("Result rows for the report.", False)])
def test_first_line_rule(first, bad):
    assert _bad_first_line(first, "afmfit.reporting.rows") is bad
