"""File-format registry: which reader loads a force-curve file, chosen by suffix and a sniff.

A :class:`Recipe` names a reader: the suffixes it claims, an optional ``sniff`` that looks
inside the file, and ``load``. :func:`afmfit.curves.io.load_curves` tries the recipes that
claim a file's suffix, the most recently registered first; a recipe whose ``sniff`` says no,
or whose ``load`` returns None, passes the file on to the next one. Built in, in the order
tried: the fast JPK reader (:mod:`afmfit.curves.jpk`), afmformats (JPK files the fast reader
declines, Asylum ``.ibw``, AFM Workshop ``.csv``/``.zip``, NT-MDT and Chiaro ``.txt``,
afmformats' ``.tab``/``.h5``) and the plain CSV/TSV reader (:mod:`afmfit.curves.plaintext`).

A format from outside the package::

    from afmfit.curves.formats import Recipe, register_format
    register_format(Recipe("my-format", (".myc",), load=lambda request: [...]))
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from afmfit.curves.views import LiveNames
from afmfit.errors import InputError

if TYPE_CHECKING:
    from afmfit.curves.curve import Curve

__all__ = [
    "LoadRequest",
    "Recipe",
    "SUPPORTED_SUFFIXES",
    "get_format",
    "recipes_for",
    "register_format",
    "unregister_format",
]


@dataclass
class LoadRequest:
    """What a recipe is asked to read: the file and the user's options (SI).

    Attributes
    ----------
    path : Path
        The file.
    units : mapping or str or None
        Units of unlabelled table columns (``--units``); only recipes with ``units=True`` get
        a non-empty value.
    overrides : dict
        Calibration given by the user, keyed by the :mod:`afmfit.curves.curve` metadata keys
        (N/m, m/V, m, dimensionless); recipes with ``calibrates=True`` apply them themselves.
    """

    path: Path
    units: Mapping[str, str] | str | None = None
    overrides: dict[str, float] = field(default_factory=dict)
    _data: bytes | None = field(default=None, repr=False)

    def data(self) -> bytes:
        """The file's bytes, read once (InputError when the file cannot be read)."""
        if self._data is None:
            try:
                self._data = self.path.read_bytes()
            except OSError as exc:
                raise InputError(
                    f"{self.path}: cannot read the file ({exc.strerror or exc})"
                ) from None
        return self._data

    @property
    def data_if_read(self) -> bytes | None:
        """The bytes if a sniff has already read them, else None (the reader reads itself)."""
        return self._data

    def head(self, n: int = 4096) -> str:
        """The first `n` bytes as text (undecodable bytes replaced)."""
        return self.data()[:n].decode("utf-8", errors="replace")


@dataclass(frozen=True)
class Recipe:
    """One file format: its name, suffixes, an optional sniff and the loader.

    Parameters
    ----------
    name : str
        Unique name, e.g. ``"jpk"``.
    suffixes : sequence of str
        Lower-case file suffixes with the dot, e.g. ``(".jpk-force",)``.
    load : callable
        ``load(request: LoadRequest) -> list[Curve] | None``; None declines the file (the next
        recipe for the suffix gets it). Raise :class:`afmfit.errors.InputError` for a file of
        this format that cannot be used, with one line saying why.
    sniff : callable, optional
        ``sniff(request) -> bool``: whether the file is of this format (read its head with
        ``request.head()``); None claims every file with one of the suffixes.
    units : bool
        The reader honours ``--units`` (plain tables); for other recipes ``--units`` is an
        error.
    calibrates : bool
        ``load`` applies ``request.overrides`` itself (e.g. rescales a force computed with
        the file's spring constant); otherwise they are written into each curve's metadata
        after loading.
    description : str
        One line for listings.
    stream : callable, optional
        ``stream(request, start, stop) -> (n_curves, iterator of Curve) | None``: the curves
        start..stop-1 (stop None: to the end) read one at a time, for files too large to hold
        (a force map); None declines and ``load`` reads the file. Like a ``calibrates``
        loader, it applies ``request.overrides`` itself.

    Raises
    ------
    ValueError
        For an empty name, a suffix without a leading dot, or a non-callable load/sniff.
    """

    name: str
    suffixes: Sequence[str]
    load: Callable[[LoadRequest], list[Curve] | None]
    sniff: Callable[[LoadRequest], bool] | None = None
    units: bool = False
    calibrates: bool = False
    description: str = ""
    stream: Callable[..., tuple[int, Iterator[Curve]] | None] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError("a file-format recipe needs a non-empty name")
        suffixes = (self.suffixes,) if isinstance(self.suffixes, str) else tuple(self.suffixes)
        if not suffixes or any(not isinstance(s, str) or not s.startswith(".") or len(s) < 2
                               for s in suffixes):
            raise ValueError(f"recipe {self.name!r}: suffixes must be like '.csv', got "
                             f"{self.suffixes!r}")
        object.__setattr__(self, "suffixes", tuple(s.lower() for s in suffixes))
        if not callable(self.load) or any(f is not None and not callable(f)
                                          for f in (self.sniff, self.stream)):
            raise ValueError(f"recipe {self.name!r}: load, sniff and stream must be callables")

    def accepts(self, request: LoadRequest) -> bool:
        """Whether this recipe claims the file: its suffix, then its sniff."""
        if request.path.suffix.lower() not in self.suffixes:
            return False
        return True if self.sniff is None else bool(self.sniff(request))


_RECIPES: list[Recipe] = []  # in registration order; tried newest first


def register_format(recipe: Recipe, *, replace: bool = False) -> Recipe:
    """Add a file format to the registry; returns it (usable as a decorator's result).

    Parameters
    ----------
    recipe : Recipe
        The format. It is tried before the recipes registered earlier for the same suffixes.
    replace : bool
        Replace a registered recipe of the same name instead of raising.

    Returns
    -------
    Recipe
        `recipe`.

    Raises
    ------
    ValueError
        When a recipe of that name is registered and `replace` is false.
    """
    if not isinstance(recipe, Recipe):
        raise TypeError("register_format takes a Recipe")
    old = [r for r in _RECIPES if r.name == recipe.name]
    if old and not replace:
        raise ValueError(f"a file format named {recipe.name!r} is already registered")
    for r in old:
        _RECIPES.remove(r)
    _RECIPES.append(recipe)
    return recipe


def unregister_format(name: str) -> Recipe:
    """Remove the recipe called `name` from the registry.

    Parameters
    ----------
    name : str

    Returns
    -------
    Recipe
        The recipe removed.

    Raises
    ------
    KeyError
        No recipe of that name.
    """
    recipe = get_format(name)
    _RECIPES.remove(recipe)
    return recipe


def get_format(name: str) -> Recipe:
    """The registered recipe called `name`.

    Parameters
    ----------
    name : str

    Returns
    -------
    Recipe

    Raises
    ------
    KeyError
        No recipe of that name.
    """
    for r in _RECIPES:
        if r.name == name:
            return r
    raise KeyError(name)


def formats() -> tuple[Recipe, ...]:
    """Every registered recipe, in the order they are tried."""
    return tuple(reversed(_RECIPES))


def recipes_for(suffix: str) -> list[Recipe]:
    """The recipes claiming a suffix, in the order they are tried.

    Parameters
    ----------
    suffix : str
        With the dot, any case (``".CSV"`` and ``".csv"`` are the same).

    Returns
    -------
    list of Recipe
    """
    s = suffix.lower()
    return [r for r in formats() if s in r.suffixes]


def _suffixes() -> tuple[str, ...]:
    seen: dict[str, None] = {}
    for r in _RECIPES[::-1]:
        seen.update(dict.fromkeys(r.suffixes))
    return tuple(seen)


#: every suffix some recipe claims (a live view: formats registered later appear in it)
SUPPORTED_SUFFIXES: Sequence[str] = LiveNames(_suffixes)


def _builtin() -> None:
    # registered oldest first: the generic plain-table reader is tried last
    from afmfit.curves import vendor

    register_format(Recipe(
        "plaintext", (".csv", ".tsv", ".txt", ".dat"), vendor.load_plaintext, units=True,
        description="plain CSV/TSV table (afmfit.curves.plaintext)"))
    register_format(Recipe(
        "afmformats", vendor.AFMFORMATS_SUFFIXES, vendor.load_afmformats,
        sniff=vendor.sniff_afmformats, calibrates=True,
        description="vendor files through afmformats"))
    register_format(Recipe(
        "jpk", vendor.JPK_SUFFIXES, vendor.load_jpk_fast, calibrates=True,
        stream=vendor.stream_jpk_fast,
        description="JPK force-distance files (afmfit.curves.jpk; afmformats for the rest)"))


_builtin()
