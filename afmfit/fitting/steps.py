"""Fits written as steps: generators that pause where they need a least-squares solve.

A fit that can be batched with other curves' fits yields a *request* (an object with a
``solve()`` method: :class:`afmfit.fitting.engine.FitRequest`,
:class:`afmfit.fitting.refits.RefitRequest`, :class:`afmfit.fitting.start.GridRequest`) and
is sent back the answer. Run alone
(:func:`answer_alone`) each request is solved at once; :func:`afmfit.fitting.many.fit_many`
collects the requests of many curves and solves those that can share a batch together, the
same answers to the last bit.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

__all__ = ["answer", "answer_alone", "resume"]


def answer_alone(steps: Generator[Any, Any, Any]) -> Any:
    """Run a fit written as steps, each request solved alone; returns what the generator
    returns. A request whose solving raises has the exception thrown into the steps where
    they paused, as if raised there (the stage around it records it)."""
    try:
        got = None
        while True:
            got = answer(resume(steps, got))
    except StopIteration as stop:
        return stop.value


def answer(req) -> Any:
    """``req.solve()``, or the exception it raised."""
    try:
        return req.solve()
    except Exception as exc:  # noqa: BLE001 - handed back to the curve's own stage
        return exc


def resume(steps: Generator, got):
    """Send `got` into paused steps (None starts them), or throw it in if it is an
    exception; returns their next request (StopIteration: their result)."""
    if isinstance(got, Exception):
        return steps.throw(got)
    return steps.send(got)
