"""C code generation of the NLP functions: one C file per problem, compiled once and cached.

The functions f/g, their first derivatives and the Hessians are generated as one C file, compiled with
the system compiler ($CC, else gcc) on first use, and cached as a shared library in $TFNMPC_CACHE_DIR,
else $XDG_CACHE_HOME/tfnmpc_ros, else ~/.cache/tfnmpc_ros. The file name is a hash of the generated C
source, the compiler command and flags and the CasADi version: any change of problem (N, weights,
bounds in the expressions, terrain slots) or options gives a new file, an unchanged problem loads in
milliseconds. If compiling or loading fails (no compiler, broken $CC, read-only cache) the caller uses
the interpreted functions and warns once per process (`warn_once`); it never fails for that reason.

`BufferedFunction` calls a built Function on preallocated numpy arrays: the hot path allocates nothing.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shlex
import subprocess
import tempfile
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from .options import SolverOptions

log = logging.getLogger("tfnmpc_ros.core.guidance.solvers")

_warned: set[str] = set()


def warn_once(key: str, message: str) -> None:
    """Log and warn `message` once per process for `key`."""
    if key in _warned:
        return
    _warned.add(key)
    log.warning(message)
    warnings.warn(message, RuntimeWarning, stacklevel=3)


def cache_dir(options: SolverOptions | None = None) -> Path:
    if options is not None and options.cache_dir:
        return Path(options.cache_dir)
    if os.environ.get("TFNMPC_CACHE_DIR"):
        return Path(os.environ["TFNMPC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tfnmpc_ros"


def _compiler() -> list[str]:
    return shlex.split(os.environ.get("CC") or "gcc")


def compile_functions(name: str, functions: list[ca.Function], options: SolverOptions):
    """Generate `functions` as one C file, compile (cached by hash) and load them.

    Returns (list of external Functions, path of the library) or (None, reason) on any failure.
    """
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for fun in functions:
        gen.add(fun)
    source = gen.dump()
    cc = _compiler()
    key = hashlib.sha256("\0".join([source, " ".join(cc), " ".join(options.cflags), ca.__version__])
                         .encode()).hexdigest()[:20]
    folder = cache_dir(options)
    lib = folder / f"{name}-{key}.so"
    if not lib.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
                src = Path(tmp) / f"{name}.c"
                src.write_text(source)
                out = Path(tmp) / "lib.so"
                t0 = time.perf_counter()
                proc = subprocess.run([*cc, *options.cflags, str(src), "-o", str(out), "-lm"],
                                      capture_output=True, text=True, timeout=900)
                if proc.returncode != 0:
                    return None, f"compiler {' '.join(cc)!r} failed: {proc.stderr.strip()[:300]}"
                os.replace(out, lib)  # atomic: concurrent builders never load a half-written file
                log.info("compiled %s in %.1f s -> %s", name, time.perf_counter() - t0, lib)
        except (OSError, subprocess.SubprocessError) as exc:
            return None, f"cannot compile with {' '.join(cc)!r}: {exc}"
    try:
        return [ca.external(fun.name(), str(lib)) for fun in functions], lib
    except RuntimeError as exc:
        return None, f"cannot load {lib}: {str(exc).splitlines()[0]}"


class BufferedFunction:
    """A dense CasADi Function called on preallocated numpy arrays through `Function.buffer()`: a few
    microseconds per call where the plain call spends ~0.1 ms converting numpy arrays. The returned
    arrays are overwritten by the next call: copy what you keep."""

    def __init__(self, fun: ca.Function):
        self._buf, self._call = fun.buffer()
        self.args = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        self.res = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[np.ndarray]:
        for a, v in zip(self.args, args):
            a[:] = v
        self._call()
        return self.res
