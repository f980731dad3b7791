"""A pool of worker processes that survives one of them dying.

A worker killed by the system (out of memory) or by a crash in a library breaks a
:class:`~concurrent.futures.ProcessPoolExecutor`: every task in it fails with
``BrokenProcessPool``, whichever worker ran it. :func:`surviving_results` keeps at most two
tasks per worker in the pool, so that a death costs only those; it fits them again as
*suspects*, one at a time in a fresh pool (a suspect that succeeds alone was not the one that
killed), halving a suspect that fails alone until the single item that kills is found, and
goes on with the rest in parallel. The work of a batch is done once, plus the suspects' work
again and a fresh pool per death.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator, Sequence

#: tasks in the pool at a time per worker (two keep each worker busy while the results of
#: the other are handed on; a death costs at most these)
IN_FLIGHT_PER_JOB = 2


def surviving_results(groups: Sequence[list], work: Callable, args_of: Callable, jobs: int,
                      lone: Callable, *, pool: Callable) -> Iterator[tuple[list, list]]:
    """(group, its results) of every group of items, computed by `jobs` worker processes;
    the groups done first come first.

    Parameters
    ----------
    groups : sequence of list
        The tasks: each a list of items, computed together.
    work : callable
        Module-level (picklable): ``work(args_of(group))`` -> one result per item.
    args_of : callable
        The argument of `work` for a group (or a run of its items), made in this process.
    jobs : int
        Worker processes.
    lone : callable
        ``lone(item, exc)`` -> the result of one item whose task failed while it ran alone in
        the pool (its worker died, or it raised `exc`): the caller's last word on it (an item
        that holds parts, a range of curves, may be split and fitted again there).
    pool : callable
        ``pool(n)`` -> a context manager giving a fresh ProcessPoolExecutor of `n` workers.
    """
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    queue = deque((list(g), False) for g in groups)  # (items, a suspect: run alone)
    while queue:
        last_word = []  # (item, exc) of the suspects that failed alone: after this pool
        with pool(int(jobs)) as ex:
            running: dict = {}
            broken = False
            while queue or running:
                while queue and not broken and _may_start(queue[0][1], running, jobs):
                    items, suspect = queue[0]
                    try:
                        running[ex.submit(work, args_of(items))] = (items, suspect)
                    except BrokenProcessPool:  # it broke since the last results were read
                        broken = True
                        break
                    queue.popleft()
                if not running:
                    break  # the pool broke with nothing left in it: a fresh one
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                retry = []
                for fut in done:
                    items, suspect = running.pop(fut)
                    try:
                        res = fut.result()
                    except Exception as exc:  # noqa: BLE001 - BrokenProcessPool, or it raised
                        broken = broken or isinstance(exc, BrokenProcessPool)
                        if not suspect:
                            retry.append(items)
                        elif len(items) > 1:
                            half = len(items) // 2
                            retry += [items[:half], items[half:]]
                        else:
                            last_word.append((items[0], exc))
                        continue
                    yield items, res
                queue.extendleft((items, True) for items in reversed(retry))
        # the caller may start processes of its own: only once this pool is shut down
        for item, exc in last_word:
            yield [item], [lone(item, exc)]


def _may_start(suspect: bool, running: dict, jobs: int) -> bool:
    """Whether the next task may join the running ones: a suspect runs alone in the pool, and
    nothing joins it; other tasks up to :data:`IN_FLIGHT_PER_JOB` per worker."""
    if suspect:
        return not running
    if any(s for _, s in running.values()):
        return False
    return len(running) < IN_FLIGHT_PER_JOB * int(jobs)

