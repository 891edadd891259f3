"""Where numba keeps the compiled kernels (`@njit(cache=True)`) of `solvers` and `hybridplan`.

Compiling them takes seconds (the scorer's and tracker's 5-15 s), so numba caches the machine code
beside the sources (the `__pycache__` folders of the packages that hold kernels): the first call
after an install is slow, every later process loads the cache (about 0.5 s). Where those folders
cannot be written (a read-only install) and no folder is named in `NUMBA_CACHE_DIR`,
`ensure_kernel_cache` points `NUMBA_CACHE_DIR` at the first writable of
`$XDG_CACHE_HOME/hybridplan/numba` (default `~/.cache`) and a folder in the system temp directory;
numba itself would refuse to import a cached kernel with no writable folder. `import solvers` runs
it for this package's folder, `import hybridplan` for its own.
"""

from __future__ import annotations

import getpass
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Iterable

ENV_VAR = "NUMBA_CACHE_DIR"


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _fallback_folders() -> list[Path]:
    cache_home = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = "user"
    return [Path(cache_home) / "hybridplan" / "numba", Path(tempfile.gettempdir()) / f"hybridplan-numba-{user}"]


def ensure_kernel_cache(folders: Iterable[Path]) -> Path | None:
    """Make sure numba has a writable cache folder for kernels kept in `folders` (the `__pycache__`
    folders beside their sources); returns the folder set in `NUMBA_CACHE_DIR`, or None when those
    in-tree folders are used."""
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR])
    if all(_writable(Path(folder)) for folder in folders):
        return None
    for folder in _fallback_folders():
        if _writable(folder):
            os.environ[ENV_VAR] = str(folder)
            if "numba" in sys.modules:  # numba read its environment already
                sys.modules["numba"].config.CACHE_DIR = str(folder)
            return folder
    warnings.warn("no writable folder for numba's kernel cache: set NUMBA_CACHE_DIR to one", RuntimeWarning)
    return None
