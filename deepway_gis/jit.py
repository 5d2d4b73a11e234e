"""Compiled kernels, shipped compiled: numba's ``njit`` with its cache inside the package.

The few loops that numpy cannot express (the A* of ``plan.astar``, the corridor tracing and
centre-line test of ``order.corridors``, the DBSCAN of ``order.cluster``, the vehicle's
drivable sub-cells of ``vehicle.clearance`` and its point lookups of ``vehicle.lookup``) are compiled by
numba the first time they run: about 5 s on a 2-core machine, most of the first
``deepway plan`` after ``pip install`` (issue 20). So the package ships them compiled:

- ``deepway_gis/_jit/`` holds numba's own cache files (index + object code) of every kernel,
  for the signatures ``deepway plan`` uses, built by ``python -m deepway_gis.learn.jit_cache``
  from the source tree (it plans the sample fields with every planner and ordering).
- They are built for numba's ``generic`` CPU (plain x86-64 or aarch64 code, no host-specific
  instructions), so they load on any machine of the same architecture; the CLI selects that
  target (``use_shipped_target``, before numba is imported) unless ``NUMBA_CPU_NAME`` is set.
  The kernels are scalar loops: the generic target costs them nothing measurable.
- numba checks each cached kernel against its source file (a content hash), its own version,
  the Python version and the CPU target, and compiles as before when any of them differs
  (and caches that in the same folder, when it is writable, else in numba's usual places).
  ``tests/test_jit.py`` fails when a kernel's source changed and the cache was not rebuilt.

A program that imports numba before deepway keeps its own CPU target: deepway's kernels then
compile for it on first use (and are cached in the same folder when it is writable). Nothing
here is needed for correctness: without the folder (or with another numba), the kernels
compile as they always did.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
CACHE_DIR = PACKAGE / "_jit"
TARGET_CPU = "generic"


def use_shipped_target() -> None:
    """Compile for (and load kernels built for) the CPU target of the shipped cache. Call it
    before numba is imported (the CLI's ``main`` does); a ``NUMBA_CPU_NAME`` already set wins.
    Child processes (batch workers) inherit it."""
    os.environ.setdefault("NUMBA_CPU_NAME", TARGET_CPU)


def _register_locator() -> None:
    """Put the package's cache folder first among numba's cache locators, for the kernels of
    this package only (numba's in-tree locator, pointed at ``_jit/<module path>``)."""
    try:
        from numba.core import caching

        base = getattr(caching, "InTreeCacheLocator", None) or caching._InTreeCacheLocator
        impl = caching.FunctionCache._impl_class
    except (ImportError, AttributeError):  # another numba: its own caching, as before
        return
    if any(getattr(c, "_deepway", False) for c in impl._locator_classes):
        return

    class ShippedLocator(base):
        _deepway = True

        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            rel = Path(py_file).resolve().relative_to(PACKAGE).with_suffix("")
            self._cache_path = str(CACHE_DIR.joinpath(*rel.parts))

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                Path(py_file).resolve().relative_to(PACKAGE)
            except (ValueError, OSError):
                return None  # not one of ours
            return super().from_function(py_func, py_file)  # None when the folder is not writable

    impl._locator_classes = [ShippedLocator, *impl._locator_classes]


def in_background(fn, *args, **kwargs):
    """Start ``fn(*args, **kwargs)`` in a thread; returns a function that waits for it
    and returns its result (or raises its exception), once or many times. The kernels
    release the GIL (``njit``), as OpenCV and numpy's array loops do: a grid built in the
    background runs beside the network or the ordering on the other core."""
    import threading

    out: dict = {}

    def run():
        try:
            out["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 (re-raised in the caller's thread)
            out["error"] = exc

    # not a daemon: the interpreter waits for it before it shuts down (a daemon thread still in
    # OpenCV's C++ when a Ctrl-C ends the run is unwound by force there, and the process aborts)
    thread = threading.Thread(target=run, name=f"deepway-{getattr(fn, '__name__', 'job')}", daemon=False)
    thread.start()

    def result():
        thread.join()
        if "error" in out:
            raise out["error"]
        return out["value"]

    return result


def when_asked(fn, *args, **kwargs):
    """``in_background``'s interface without the thread: ``fn(*args, **kwargs)`` computed in
    the caller's thread the first time the returned function is called, then kept."""
    out: list = []

    def result():
        if not out:
            out.append(fn(*args, **kwargs))
        return out[0]

    return result


KERNELS: dict = {}  # "module.name" -> dispatcher of every kernel defined with ``njit`` (modules imported)


def njit(fn=None, *, inline: bool = False):
    """``numba.njit(cache=True)`` with the package's cache folder first. The first kernel
    module imported selects the shipped target (``use_shipped_target``) when numba is not
    imported yet, so library users load the shipped kernels too; a program that imported numba
    before deepway keeps its own target, and deepway's kernels compile for it on first use.
    ``@njit(inline=True)``: numba inlines the kernel into the kernels that call it (a small
    helper in a hot loop: no call, no reference counting of the arrays it is passed).
    Every kernel releases the GIL (``nogil``): none touches a Python object, and
    ``in_background`` runs them beside the main thread."""
    if fn is None:
        return lambda f: njit(f, inline=inline)
    import sys

    if "numba" not in sys.modules:
        use_shipped_target()
    import numba

    _register_locator()
    kernel = numba.njit(cache=True, nogil=True, inline="always" if inline else "never")(fn)
    KERNELS[f"{fn.__module__}.{fn.__name__}"] = kernel
    return kernel
