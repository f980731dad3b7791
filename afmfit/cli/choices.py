"""Click choices read from a registry when first needed, so a name registered by a plugin is
offered and ``import afmfit.cli`` stays light (the registries import numpy)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import click


class RegistryChoice(click.Choice):
    """A :class:`click.Choice` whose choices are ``names()``, called when the option is
    parsed or its help shown (not when the command is defined)."""

    def __init__(self, names: Callable[[], Sequence[str]]):
        self._names = names
        super().__init__(())

    @property
    def choices(self) -> tuple[str, ...]:
        return tuple(self._names())

    @choices.setter
    def choices(self, value) -> None:  # click.Choice.__init__ sets it: read names() instead
        pass


def onset_choices() -> list[str]:
    """``--onset``: ``fit`` and the onset registry's methods
    (:data:`afmfit.curves.onset.ONSET_CHOICES`)."""
    from afmfit.curves.onset import ONSET_CHOICES

    return list(ONSET_CHOICES)


def model_choices() -> list[str]:
    """``--model``: ``table`` and the force-model registry's contact models
    (:func:`afmfit.fitting.modelchoice.model_choices`), plus its adhesive ones, accepted here
    so that :func:`~afmfit.fitting.modelchoice.check_model` can say to use ``--adhesion``."""
    from afmfit.fitting.modelchoice import model_choices as names
    from afmfit.fitting.models import available_models

    return names() + sorted(set(available_models()) - set(names()))
