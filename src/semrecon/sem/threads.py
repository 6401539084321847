"""Parallel bands for the tracer: one view's rays shaded side by side.

Every ray is traced and shaded independently, so bands of a frame's rays can run on
separate cores with results identical to one pass (the bands follow the cone tiles' rows).
By default a process uses up to two bands at once (this project's machines have two
cores); series that render frames in several worker processes give each worker its share
(:func:`set_render_threads`), and the environment variable ``SEMRECON_RENDER_THREADS``
overrides the default.

Where the platform can fork, the extra bands run in forked child processes
(:func:`map_in_forks`): the marching loops spend much of their time in short NumPy calls
with the GIL held, so threads barely overlap (a 640×480 frame gained nothing from two
threads on two cores), while a forked child inherits the scene copy-on-write and returns
its band's arrays through a pipe. Elsewhere, or with ``SEMRECON_RENDER_FORK=0``, they run in
threads (:func:`map_in_threads`).
"""

from __future__ import annotations

import os
import pickle
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = ["map_in_bands", "map_in_forks", "map_in_threads", "render_threads",
           "set_render_threads"]

#: Threads of this process (None: the default).
_threads: int | None = None
#: (pid, size, pool): a pool is never inherited across fork (its threads would be missing).
_pool: tuple[int, int, ThreadPoolExecutor] | None = None


def render_threads() -> int:
    """Threads one view may use: :func:`set_render_threads`, else the environment
    variable ``SEMRECON_RENDER_THREADS``, else min(2, CPU count)."""
    if _threads is not None:
        return _threads
    value = os.environ.get("SEMRECON_RENDER_THREADS", "")
    if value.strip().isdigit() and int(value) >= 1:
        return int(value)
    return max(1, min(2, os.cpu_count() or 1))


def set_render_threads(count: int | None) -> None:
    """Use ``count`` threads per view in this process (None: back to the default)."""
    global _threads
    if count is not None and (isinstance(count, bool) or not isinstance(count, int)
                              or count < 1):
        raise ValueError(f"render threads must be a positive integer, got {count!r}.")
    _threads = count


def map_in_threads(function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """``[function(item) for item in items]``, the items in parallel threads."""
    global _pool
    if len(items) <= 1:
        return [function(item) for item in items]
    pid = os.getpid()
    if _pool is None or _pool[0] != pid or _pool[1] < len(items):
        size = max(len(items), render_threads())
        _pool = (pid, size, ThreadPoolExecutor(max_workers=size,
                                               thread_name_prefix="semrecon-render"))
    return list(_pool[2].map(function, items))


def _read_all(fd: int) -> bytes:
    with os.fdopen(fd, "rb") as stream:
        return stream.read()


def map_in_forks(function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """``[function(item) for item in items]``: the first item here, each other one in a
    forked child process that sends its (picklable) result back through a pipe.

    The children only compute and write to their pipe, then leave with ``os._exit`` (no
    atexit handlers, no buffered output of the parent flushed twice). An exception in a
    child is raised here again.
    """
    if len(items) <= 1:
        return [function(item) for item in items]
    children = []
    try:
        for item in items[1:]:
            read, write = os.pipe()
            with warnings.catch_warnings():
                # Python ≥ 3.12 warns that fork() in a threaded process may deadlock; the
                # child only runs NumPy on inherited data and writes its pipe.
                warnings.simplefilter("ignore", DeprecationWarning)
                pid = os.fork()
            if pid == 0:  # the child
                status = 0
                try:
                    os.close(read)
                    try:
                        payload = pickle.dumps((True, function(item)), protocol=5)
                    except BaseException as error:  # handed to the parent
                        status = 1
                        try:
                            payload = pickle.dumps((False, error), protocol=5)
                            pickle.loads(payload)  # some exceptions pickle but do not load
                        except Exception:
                            payload = pickle.dumps((False, RuntimeError(
                                f"{type(error).__name__}: {error}")))
                    with os.fdopen(write, "wb") as stream:
                        stream.write(payload)
                finally:
                    os._exit(status)
            os.close(write)
            children.append((pid, read))
        results = [function(items[0])]
    except BaseException:
        for pid, read in children:
            os.close(read)
            os.waitpid(pid, 0)
        raise
    failure = None
    for pid, read in children:
        payload = _read_all(read)  # before waiting: a full pipe would block the child
        os.waitpid(pid, 0)
        try:
            ok, value = pickle.loads(payload)
        except Exception:  # the child died before it wrote (killed, out of memory)
            ok, value = False, RuntimeError("a render band's child process ended without "
                                            "a result")
        if not ok and failure is None:
            failure = value
        results.append(value)
    if failure is not None:
        raise failure
    return results


def map_in_bands(function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """:func:`map_in_forks` where the platform forks (unless ``SEMRECON_RENDER_FORK=0``),
    else :func:`map_in_threads`."""
    if hasattr(os, "fork") and os.environ.get("SEMRECON_RENDER_FORK", "1") != "0":
        return map_in_forks(function, items)
    return map_in_threads(function, items)
