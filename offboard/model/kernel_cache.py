"""Where numba caches a module's kernels: a directory named by the sources compiled into them.

numba checks a cached kernel against its own file only, yet a kernel holds compiled copies of
every kernel it calls and of the constants it reads, which may live in other files. After an
edit of one of those (or a ``git pull`` that changes only them) numba would load the old
machine code. So each kernel module's cache directory is named by a digest of

* the module's own source,
* the source of every module it imports at its top level (constants are frozen in as values),
* and, through the imported modules that define kernels themselves, theirs, recursively.

An edit of any of these gives the module a new directory, and its kernels compile afresh once;
kernels of modules that do not depend on the edited file keep their cache. The two most
recently used directories of each module are kept (switching between two checkouts of a branch
reuses both), older ones are deleted.

The root is ``__pycache__/kernels`` in the package's folder, or, where that is not writable,
``quad-offboard/kernels`` in the user's cache (``XDG_CACHE_HOME``, by default ``~/.cache``); a
``NUMBA_CACHE_DIR`` the user set is the root's parent instead.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

KEPT_VERSIONS = 2  # cache directories kept per kernel module
_digests: dict[str, str] = {}
_lock = threading.Lock()


@functools.cache
def _file_digest(path: str, mtime_ns: int, size: int) -> bytes:
    with open(path, "rb") as source:
        return hashlib.sha256(source.read()).digest()


def _content_digest(path: str) -> bytes:
    stat = os.stat(path)
    return _file_digest(path, stat.st_mtime_ns, stat.st_size)


_FROM_IMPORT = re.compile(r"^from[ \t]+([\w.]+)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.MULTILINE)
_IMPORT = re.compile(r"^import[ \t]+([^\n#]+)", re.MULTILINE)


@functools.cache
def _imported_names(path: str, mtime_ns: int, size: int) -> tuple[str, ...]:
    """The absolute module names a source file imports at its top level (statements that start
    a line), ``from a import b`` giving both ``a`` and ``a.b`` (``b`` may be a submodule). A
    pattern, not the parser: this runs at every flying command's start-up."""
    text = Path(path).read_text(encoding="utf-8")
    names: list[str] = []
    for module, imported in _FROM_IMPORT.findall(text):
        names.append(module)
        for item in re.sub(r"#[^\n]*", "", imported).strip("()").split(","):
            name = item.split(" as ")[0].strip()
            if name:
                names.append(f"{module}.{name}")
    for imported in _IMPORT.findall(text):
        names.extend(item.split(" as ")[0].strip() for item in imported.split(","))
    return tuple(names)


def _package_imports(module_name: str, package: str) -> Iterator[str]:
    """The modules of ``package`` that ``module_name`` imports at its top level (all are in
    ``sys.modules``: the module has run)."""
    path = _source_of(module_name)
    if path is None:
        return
    stat = os.stat(path)
    for name in _imported_names(path, stat.st_mtime_ns, stat.st_size):
        if (name == package or name.startswith(package + ".")) and name in sys.modules:
            yield name


def _source_of(module_name: str) -> str | None:
    module = sys.modules.get(module_name)
    path = getattr(module, "__file__", None)
    return path if path and path.endswith(".py") and os.path.isfile(path) else None


def dependency_sources(module_name: str, defines_kernels: Callable[[str], bool]) -> list[str]:
    """The source files whose content a kernel module's compiled kernels depend on (see the
    module docstring): the module, what it imports from its top-level package, and recursively
    what those of them that define kernels (``defines_kernels(name)``) import from it."""
    package = module_name.partition(".")[0]
    seen: set[str] = set()
    files: set[str] = set()
    pending = [module_name]
    while pending:
        name = pending.pop()
        if name in seen:
            continue
        seen.add(name)
        path = _source_of(name)
        if path is not None:
            files.add(path)
        if name == module_name or defines_kernels(name):
            pending.extend(_package_imports(name, package))
    return sorted(files)


def source_digest(module_name: str, defines_kernels: Callable[[str], bool]) -> str:
    """A digest of the contents of :func:`dependency_sources` (the file names left out, so a
    moved checkout keeps its caches)."""
    digest = hashlib.sha256()
    for path in dependency_sources(module_name, defines_kernels):
        digest.update(_content_digest(path))
    return digest.hexdigest()[:20]


def _writable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(directory, os.W_OK)


@functools.lru_cache(maxsize=1)
def cache_root(user_cache_dir: str) -> Path:
    """The folder the kernel modules' cache directories live in (see the module docstring)."""
    if user_cache_dir:
        return Path(user_cache_dir) / "quad-offboard"
    in_tree = Path(__file__).resolve().parents[1] / "__pycache__" / "kernels"
    if _writable(in_tree):
        return in_tree
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "quad-offboard" / "kernels"


def module_cache_dir(module_name: str, defines_kernels: Callable[[str], bool], user_cache_dir: str) -> str:
    """numba's cache directory for the kernels of ``module_name``, created; its older versions
    beyond :data:`KEPT_VERSIONS` are deleted."""
    with _lock:
        cached = _digests.get(module_name)
        if cached is not None:
            return cached
        versions = cache_root(user_cache_dir) / module_name
        directory = versions / source_digest(module_name, defines_kernels)
        directory.mkdir(parents=True, exist_ok=True)
        os.utime(directory)  # most recently used
        _prune(versions)
        _digests[module_name] = str(directory)
        return str(directory)


def _prune(versions: Path) -> None:
    def used(path: Path) -> float:
        try:
            return path.stat().st_mtime
        except OSError:
            return 0.0

    older = sorted((p for p in versions.iterdir() if p.is_dir()), key=used, reverse=True)[KEPT_VERSIONS:]
    for stale in older:
        shutil.rmtree(stale, ignore_errors=True)
