"""Where numba caches the compiled kernels of `robot_agent`: the user's cache folder.

numba's default for ``cache=True`` is the ``__pycache__`` beside the source file, here inside
the checkout or the installed package. `cache_kernels` (called by each kernel module before
its ``@njit(cache=True)`` functions are defined) puts ours in
``<user cache folder>/fleet-elevator-broker/numba`` instead (``~/.cache/...`` on Linux, by
numba's own ``AppDirs``), unless ``NUMBA_CACHE_DIR`` is set, which numba then honours as
usual. Only functions defined in this package are redirected: a locator of ours is put first
in numba's list of cache locators and declines every other file.
"""

from __future__ import annotations

import os
from pathlib import Path

from numba.core import caching, config
from numba.misc.appdirs import AppDirs

__all__ = ["cache_kernels", "kernel_cache_dir"]

PACKAGE_DIR = Path(__file__).resolve().parent


def _cache_dir_setting() -> str:
    """numba's ``NUMBA_CACHE_DIR`` setting ('' when unset)."""
    return str(getattr(config, "CACHE_DIR", "") or "")


def kernel_cache_dir() -> Path:
    """The folder of our kernels' cache: ``NUMBA_CACHE_DIR`` if set, else the user's."""
    if _cache_dir_setting():
        return Path(_cache_dir_setting())
    base = AppDirs(appname="fleet-elevator-broker", appauthor=False).user_cache_dir
    return Path(base) / "numba"


class _UserCacheLocator(caching.UserWideCacheLocator):
    """numba's user-wide locator, in our folder, for this package's source files only."""

    def __init__(self, py_func: object, py_file: str) -> None:
        super().__init__(py_func, py_file)
        self._cache_path = str(kernel_cache_dir() / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def from_function(cls, py_func: object, py_file: str) -> _UserCacheLocator | None:
        if _cache_dir_setting() or Path(os.path.abspath(py_file)).parent != PACKAGE_DIR:
            return None  # NUMBA_CACHE_DIR wins; other packages keep numba's defaults
        return super().from_function(py_func, py_file)


def cache_kernels() -> None:
    """Make numba cache this package's kernels in `kernel_cache_dir` (idempotent)."""
    locators = caching.CacheImpl._locator_classes
    if _UserCacheLocator not in locators:
        locators.insert(0, _UserCacheLocator)
