"""numba's ``njit``, loaded when something flies rather than when a module is imported.

A command that only reads a mission (``check``, ``--help``) imports the laws, the model and the
mixer for their plain functions and validation, and should not pay for numba (its import and
the loading of every kernel from its cache take about a second). So ``njit`` here returns a
:class:`Kernel`: the plain function with numba's options, compiled (from numba's cache, with
``cache=True``) when first needed, which is

* :func:`load_kernels`, called by the constructors of what flies (a law, the plant, the flight
  step, the mock autopilot and PX4's controllers, an actuator-setpoint encoder; a mixer built
  after it warms its own kernels): every kernel defined so far is loaded
  there, before the loop that calls them starts, and any defined later is compiled as its
  module is imported (a kernel compiled at its first call stalls the loop that calls it);
* a call of the kernel, or the compilation of a kernel that calls it (the only way inside
  :func:`loading_on_first_call`, for ``simulate``, which has no real-time loop to stall).

A compiled kernel calls a :class:`Kernel` it names as it calls a numba dispatcher (numba types
it as its dispatcher). It calls a plain function it names as a global (``from m import f``, not
``m.f``) that has a kernel of its own (``f_compiled = njit(...)(f)``) through that kernel: numba
compiles the kernel's function with such names bound to their kernels (:func:`_calling_kernels`),
so a formula written once on plain helpers runs as those helpers in CPython and as their kernels
in a kernel, with no numba on the Python side. Any other attribute (``signatures``, ``py_func``,
``targetoptions``) is the dispatcher's. For the type checker a kernel is the plain function it
compiles: it is called exactly as that function. A signature may be given as a function that
returns it, for one built of ``numba.types`` (imported only when the kernel compiles).

Inside :func:`plain_python` (``check`` building a law to judge its gains) every kernel runs
its own source in CPython and nothing is loaded: the same code, without numba."""

from __future__ import annotations

import functools
import importlib
import importlib.abc
import threading
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar, cast

Function = TypeVar("Function", bound=Callable[..., Any])

_defined: list[Kernel] = []
_kernel_of: dict[Callable[..., Any], Kernel] = {}  # the first kernel defined of each plain function
_user_cache_dirs: list[str] = []  # numba's CACHE_DIR as the user set it, while kernels are built
_loaded = False  # load_kernels() has run: a kernel defined from now on compiles at once
_plain = 0  # inside plain_python(): kernels run their source in CPython
_on_first_call = 0  # inside loading_on_first_call(): load_kernels() leaves each kernel to its first call
# one thread loads at a time (the embedded mock and the client build theirs side by side); re-entrant:
# compiling a kernel loads the kernels it calls
_loading = threading.RLock()


class Kernel:
    """One numba kernel of ``function``, compiled on first need (see the module docstring)."""

    def __init__(self, function: Callable[..., Any], signature: tuple[Any, ...], options: dict[str, Any]) -> None:
        self.py_func = function
        self._signature = signature
        self._options = options
        self._dispatcher: Any = None
        functools.update_wrapper(self, function)

    def compiled(self) -> Any:
        """numba's dispatcher of this kernel (loaded or compiled now, the first time)."""
        if self._dispatcher is None:
            with _loading:
                if self._dispatcher is None:
                    _teach_numba()
                    from numba import njit as numba_njit

                    signature = (s() if isinstance(s, types.FunctionType) else s for s in self._signature)
                    function = _calling_kernels(self)  # its helpers' kernels are built first, each cached as its own
                    with _cache_keyed_on_sources(self.py_func.__module__, bool(self._options.get("cache"))):
                        self._dispatcher = numba_njit(*signature, **self._options)(function)
        return self._dispatcher

    @property
    def loaded(self) -> bool:
        """Whether numba has this kernel (it may still compile more signatures of a lazy one)."""
        return self._dispatcher is not None

    def __call__(self, *args: Any) -> Any:
        if _plain and self._dispatcher is None:
            return self.py_func(*args)
        return self.compiled()(*args)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.compiled(), name)

    def __reduce__(self) -> tuple[Callable[[str, str], Kernel], tuple[str, str]]:
        return _kernel_named, (self.py_func.__module__, self.py_func.__qualname__)

    def __repr__(self) -> str:
        state = "loaded" if self.loaded else "not loaded"
        return f"<kernel {self.py_func.__module__}.{self.py_func.__qualname__} ({state})>"


def _global_names(code: types.CodeType) -> Iterator[str]:
    yield from code.co_names
    for constant in code.co_consts:
        if isinstance(constant, types.CodeType):
            yield from _global_names(constant)


def _calling_kernels(kernel: Kernel) -> Callable[..., Any]:
    """The function numba compiles for ``kernel``: its plain function, or, where that reads
    global names holding plain functions that have a kernel (other than this one), the same
    code with those names bound to their kernels' dispatchers (numba cannot call a plain
    function; it inlines a dispatcher's own ``py_func``). The globals are read now, when the
    kernel is first built. Another kernel inlines a :class:`Kernel` from its plain function,
    so one that calls such helpers is not inlined."""
    function = kernel.py_func
    if not isinstance(function, types.FunctionType):
        return function
    namespace = function.__globals__
    helpers: dict[str, Kernel] = {}
    for name in set(_global_names(function.__code__)):
        value = namespace.get(name)
        helper = _kernel_of.get(value) if isinstance(value, types.FunctionType) else None
        if helper is not None and helper is not kernel:
            helpers[name] = helper
    if not helpers:
        return function
    if kernel._options.get("inline", "never") != "never":
        raise TypeError(f"{kernel!r} calls {', '.join(sorted(helpers))} through their kernels: it cannot be inlined")
    swaps = {name: helper.compiled() for name, helper in helpers.items()}
    bound = types.FunctionType(
        function.__code__, {**namespace, **swaps}, function.__name__, function.__defaults__, function.__closure__
    )
    bound.__kwdefaults__ = function.__kwdefaults__
    bound.__qualname__ = function.__qualname__
    bound.__doc__ = function.__doc__
    return bound


def _kernel_named(module: str, qualname: str) -> Kernel:
    found: Any = importlib.import_module(module)
    for part in qualname.split("."):
        found = getattr(found, part)
    if isinstance(found, Kernel):
        return found
    # a ``name = njit(...)(function)`` kernel: the module's name is the plain function's
    return next(k for k in _defined if k.py_func.__module__ == module and k.py_func.__qualname__ == qualname)


def _defines_kernels(module_name: str) -> bool:
    return any(kernel.py_func.__module__ == module_name for kernel in _defined)


@contextmanager
def _cache_keyed_on_sources(module_name: str, cached: bool) -> Iterator[None]:
    """numba caches the kernel being built in its module's directory of
    :mod:`offboard.model.kernel_cache` (named by every source compiled into it), not beside its
    file: numba checks a cached kernel against its own file only. numba's locator takes
    ``CACHE_DIR`` when the kernel is built, so it is set for that time alone and other numba
    code in the process caches where it did."""
    if not cached:
        yield
        return
    from offboard.model.kernel_cache import module_cache_dir

    config: Any = importlib.import_module("numba.core.config")  # its settings are set at run time

    previous = config.CACHE_DIR
    # a kernel built while another builds (a helper it calls) is cached under the user's root too
    user_cache_dir = _user_cache_dirs[0] if _user_cache_dirs else previous
    config.CACHE_DIR = module_cache_dir(module_name, _defines_kernels, user_cache_dir)
    _user_cache_dirs.append(user_cache_dir)
    try:
        yield
    finally:
        _user_cache_dirs.pop()
        config.CACHE_DIR = previous


_taught = False


def _teach_numba() -> None:
    """numba types a :class:`Kernel` a compiled function names as the kernel's dispatcher."""
    global _taught
    if _taught:
        return
    _load_numba_without_its_probes()
    from numba import typeof
    from numba.extending import typeof_impl

    type_of = cast(Callable[..., Any], typeof)

    @typeof_impl.register(Kernel)
    def _typeof_kernel(kernel: Kernel, context: Any) -> Any:
        return type_of(kernel.compiled(), context)

    _taught = True


class _RefusePackage(importlib.abc.MetaPathFinder):
    """Refuses to import a package and its submodules (the parent is imported before its child)
    in the thread that installed it; other threads import as ever."""

    def __init__(self, package: str) -> None:
        self.package = package
        self.thread = threading.get_ident()

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> None:
        if threading.get_ident() != self.thread:
            return
        if fullname == self.package or fullname.startswith(self.package + "."):
            raise ImportError(f"{fullname} is not probed at numba's start-up")


# (numba's module, the package it probes for at import): what a flying command's start-up skips.
# numba.np.arraymath imports scipy.linalg for BLAS, 0.05-0.18 s, only to choose how np.cov and
# np.corrcoef take inner products (without it, a loop); no kernel here needs BLAS, and one that
# called np.dot or np.linalg would still get it, since numba imports scipy's BLAS again when it
# types such a call. numba.core.typing.cffi_utils imports cffi and pycparser, 0.06-0.09 s, so that
# kernels may call cffi functions, which none here does.
NUMBA_PROBES = (("numba.np.arraymath", "scipy.linalg"), ("numba.core.typing.cffi_utils", "cffi"))


def _load_numba_without_its_probes() -> None:
    """Import numba's modules of :data:`NUMBA_PROBES` with their probes refused. Where the
    probed package is loaded already (scipy.linalg for a law's LQR gains), the probe finds it
    and nothing changes."""
    import sys

    for module, package in NUMBA_PROBES:
        if module in sys.modules or package in sys.modules:
            continue
        refuse = _RefusePackage(package)
        sys.meta_path.insert(0, refuse)
        try:
            importlib.import_module(module)
        finally:
            sys.meta_path.remove(refuse)


@contextmanager
def plain_python() -> Iterator[None]:
    """Kernels not loaded yet run their own source in CPython while inside, and
    :func:`load_kernels` waits: for code that builds what flies only to judge its input."""
    global _plain
    _plain += 1
    try:
        yield
    finally:
        _plain -= 1


@contextmanager
def loading_on_first_call() -> Iterator[None]:
    """:func:`load_kernels` waits while inside, and each kernel is loaded at its first call: for
    a flight with no real-time loop to stall (``simulate``), which then loads only the kernels it
    calls (a law's, not the other laws' nor PX4's position controller's)."""
    global _on_first_call
    _on_first_call += 1
    try:
        yield
    finally:
        _on_first_call -= 1


def load_kernels() -> None:
    """Load every kernel defined so far; from now on a new one compiles where it is defined."""
    global _loaded
    if _plain or _on_first_call or _loaded:
        return
    with _loading:
        for kernel in _defined:
            kernel.compiled()
        _loaded = True


def kernels_loaded() -> bool:
    """Whether :func:`load_kernels` has run in this process (something flies)."""
    return _loaded


def njit(*signature: Any, **options: Any) -> Callable[[Function], Function]:
    """numba's ``njit`` with the same arguments (a signature string, ``cache``, ``inline``...),
    compiled when first needed (see the module docstring)."""

    def decorate(function: Function) -> Function:
        kernel = Kernel(function, signature, options)
        with _loading:
            _defined.append(kernel)
            _kernel_of.setdefault(function, kernel)
            if _loaded:
                kernel.compiled()
        return cast(Function, kernel)

    return decorate
