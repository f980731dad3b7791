"""Drawing primitives shared by the report's pages: an A4 page with its title, an empty panel.

Imports matplotlib (as every page module does); the package imports the page modules only
when a report is drawn.
"""

from __future__ import annotations

import matplotlib.pyplot as plt

from afmfit import __version__

PAGE_SIZE = (8.27, 11.69)  # A4 portrait, inches


def new_page(title: str):
    """A new A4 figure with `title` at the top left and the afmfit version at the bottom."""
    fig = plt.figure(figsize=PAGE_SIZE)
    fig.suptitle(title, fontsize=13, x=0.05, ha="left", y=0.985)
    fig.text(0.95, 0.01, f"afmfit {__version__}", ha="right", fontsize=7, color="0.4")
    return fig


def empty(ax, text: str) -> None:
    """Turn `ax` into a grey note `text` (no ticks): the panel has nothing to draw."""
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=8,
            color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])
