"""A pool of worker processes that survives one of them dying.

A worker killed by the system (out of memory) or by a crash in a library breaks a
:class:`~concurrent.futures.ProcessPoolExecutor`: every task in it fails with
``BrokenProcessPool``, whichever worker ran it. :func:`surviving_results` keeps at most two
tasks per worker in the pool, so that a death costs only those. Their items are fitted again
one by one as *suspects* in a fresh pool, as many at once as there are workers (the item that
kills takes down at most the other suspects running beside it); a suspect that fails again
runs *alone*, with nothing beside it, and one that fails alone gets the caller's last word
(its error rows). Then the rest of the batch goes on. A death costs a fresh pool and the
items it took down fitted again, mostly in parallel.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator, Sequence

from .errors import AfmfitError

#: tasks in the pool at a time per worker (two keep each worker busy while the results of
#: the other are handed on; a death costs at most these)
IN_FLIGHT_PER_JOB = 2
#: the kinds of task: a group of the batch, an item of a group a death took down, an item
#: that failed again as a suspect
NORMAL, SUSPECT, ALONE = "normal", "suspect", "alone"


def surviving_results(groups: Sequence[list], work: Callable, args_of: Callable, jobs: int,
                      lone: Callable, *, pool: Callable) -> Iterator[tuple[list, list]]:
    """(group, its results) of every group of items, computed by `jobs` worker processes;
    the groups done first come first (a group a death took down comes back item by item).

    Parameters
    ----------
    groups : sequence of list
        The tasks: each a list of items, computed together.
    work : callable
        Module-level (picklable): ``work(args_of(group))`` -> one result per item.
    args_of : callable
        The argument of `work` for a group (or one of its items, as a list), made here.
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

    queue = deque((list(g), NORMAL) for g in groups)
    while queue:
        last_word = []  # (item, exc) of the items that failed alone: after this pool
        with pool(int(jobs)) as ex:
            running: dict = {}
            broken = False  # or an item failed alone: end this pool, say its last word
            while queue or running:
                while queue and not broken and _may_start(queue[0][1], running, jobs):
                    items, kind = queue[0]
                    try:
                        running[ex.submit(work, args_of(items))] = (items, kind)
                    except BrokenProcessPool:  # it broke since the last results were read
                        broken = True
                        break
                    except OSError as exc:  # no process could be started (out of memory)
                        raise AfmfitError(
                            f"cannot start worker processes ({exc}); free memory and resume "
                            "the batch (--resume), or fit it in one process (--jobs 1)"
                        ) from None
                    queue.popleft()
                if not running:
                    break  # the pool broke with nothing left in it: a fresh one
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                retry = []
                for fut in done:
                    items, kind = running.pop(fut)
                    try:
                        res = fut.result()
                    except Exception as exc:  # noqa: BLE001 - BrokenProcessPool, or it raised
                        broken = broken or isinstance(exc, BrokenProcessPool)
                        if kind == NORMAL:
                            retry += [([item], SUSPECT) for item in items]
                        elif kind == SUSPECT:
                            retry.append((items, ALONE))
                        else:
                            last_word.append((items[0], exc))
                            broken = True
                        continue
                    yield items, res
                queue.extendleft(reversed(retry))
        # the caller may start processes of its own: only once this pool is shut down
        for item, exc in last_word:
            yield [item], [lone(item, exc)]


def _may_start(kind: str, running: dict, jobs: int) -> bool:
    """Whether a task of `kind` may join the running ones: suspects run among suspects only,
    one per worker; an item that failed as a suspect runs alone; the batch's own groups run
    among themselves, :data:`IN_FLIGHT_PER_JOB` per worker."""
    kinds = [k for _, k in running.values()]
    if kind == ALONE:
        return not kinds
    if kind == SUSPECT:
        return all(k == SUSPECT for k in kinds) and len(kinds) < int(jobs)
    return all(k == NORMAL for k in kinds) and len(kinds) < IN_FLIGHT_PER_JOB * int(jobs)
