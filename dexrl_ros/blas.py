"""How many threads the BLAS libraries (OpenBLAS, bundled with numpy and scipy) use, set at run
time -- OPENBLAS_NUM_THREADS only works before numpy is imported, which every node does long
before its parameters are read.

Why: OpenBLAS starts a worker per core and lets it spin for a while after each parallel call. A
learner that accumulates LSTD's sums (eq 3.2) one episode at a time wakes those workers every few
hundred milliseconds; on the 2-core machine they burnt 0.6 ms of CPU per sample, more than the
accumulation itself (0.1 ms; benchmarks/bench_fleet.py, docs/graph.md "Fleet"). The learner keeps
one thread while it accumulates and uses ``iterate_threads`` for the iteration's solves; ``dexrl
learn`` does the same, so that live and offline learning also round alike.
"""

from __future__ import annotations

import contextlib
import ctypes

_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
            "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads64_",
            "openblas_get_num_threads")


def _libs():
    """(set, get) function pairs of every OpenBLAS loaded in this process."""
    import numpy  # noqa: F401  (loads numpy's OpenBLAS)

    try:
        import scipy.linalg  # noqa: F401  (loads scipy's)
    except ImportError:
        pass
    paths = []
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                p = line.split()[-1] if line.split() else ""
                if "openblas" in p.lower() and (p.endswith(".so") or ".so." in p) and p not in paths:
                    paths.append(p)
    except OSError:
        return []
    out = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        s = next((getattr(lib, n) for n in _SETTERS if hasattr(lib, n)), None)
        g = next((getattr(lib, n) for n in _GETTERS if hasattr(lib, n)), None)
        if s is not None and g is not None:
            s.argtypes, s.restype, g.restype = [ctypes.c_int], None, ctypes.c_int
            out.append((s, g))
    return out


def set_threads(n: int) -> list:
    """Set every loaded OpenBLAS to ``n`` threads; returns the previous counts (one per library)."""
    libs = _libs()
    old = [g() for _, g in libs]
    for s, _ in libs:
        s(int(n))
    return old


def get_threads() -> list:
    return [g() for _, g in _libs()]


@contextlib.contextmanager
def threads(n: int):
    """``with threads(2): ...`` -- n BLAS threads inside, the previous counts after."""
    libs = _libs()
    old = [g() for _, g in libs]
    for s, _ in libs:
        s(int(n))
    try:
        yield
    finally:
        for (s, _), k in zip(libs, old):
            s(k)


def setup(add_threads: int, iterate_threads: int = 0):
    """A learner's two settings: ``add_threads`` BLAS threads from now on (0: leave them), and the
    context factory to wrap each iteration in (``iterate_threads``; 0: the library's default)."""
    default = get_threads()
    if add_threads:
        set_threads(add_threads)
    n = iterate_threads or (max(default) if default else 0)
    if n and n != add_threads:
        return lambda: threads(n)
    return contextlib.nullcontext
