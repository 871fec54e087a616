"""What a reward program may name: the allow-lists the validator and the sandbox share.

NumPy can read and write files (``save``, ``load``, ``memmap``, ``ndarray.tofile``), load shared
libraries (``ctypeslib``), build extensions (``f2py``) and reach arbitrary memory
(``lib.stride_tricks``). A deny-list would have to know every such door in every NumPy version, so
module attributes are allow-listed instead: the array maths a reward plausibly needs, nothing else.
Attributes of *values* (arrays, floats, dicts) cannot be typed statically, so for those a short
deny-list of the known dangerous names applies, on top of the blanket ban on ``_``-prefixed names.
"""

from __future__ import annotations

import math

ALLOWED_MODULES = ("numpy", "math", "typing")

INJECTED_MODULES = {"np": "numpy", "numpy": "numpy", "math": "math"}
"""Names bound in every program's namespace without an import (LLMs often forget the import)."""

NUMPY_ALLOWED = frozenset(
    """
    abs absolute add all allclose amax amin angle any append arange arccos arccosh arcsin arcsinh
    arctan arctan2 arctanh argmax argmin argsort argwhere around array array_equal array_split
    asarray ascontiguousarray atleast_1d atleast_2d atleast_3d average bool bool_ broadcast_arrays
    broadcast_to cbrt ceil clip column_stack concatenate conj conjugate copy copysign cos cosh
    count_nonzero cross cumprod cumsum deg2rad degrees diag diagonal diff digitize divide dot
    dtype e einsum empty empty_like equal errstate euler_gamma exp exp2 expand_dims expm1 eye
    fabs finfo flatnonzero flip fliplr flipud float16 float32 float64 float_power floating floor
    floor_divide fmax fmin fmod full full_like geomspace greater greater_equal heaviside hstack
    hypot identity iinfo imag inf inner int16 int32 int64 int8 integer interp isclose isfinite
    isinf isnan isneginf isposinf isscalar kron less less_equal linspace log log10 log1p log2
    logaddexp logaddexp2 logical_and logical_not logical_or logical_xor logspace matmul max maximum
    mean median meshgrid min minimum mod moveaxis multiply nan nan_to_num nanargmax nanargmin
    nanmax nanmean nanmedian nanmin nanprod nanstd nansum nanvar ndarray ndim negative newaxis
    nonzero not_equal number ones ones_like outer percentile pi piecewise polyval positive power
    prod ptp quantile rad2deg radians ravel real reciprocal remainder repeat reshape rint roll
    round rot90 searchsorted select shape sign signbit sin sinc sinh size sort split sqrt square
    squeeze stack std subtract sum swapaxes take tan tanh tensordot tile trace transpose trapezoid
    tril triu true_divide trunc uint8 unique unravel_index unwrap var vdot vectorize vstack where
    zeros zeros_like
    linalg.norm linalg.det linalg.inv linalg.pinv linalg.solve linalg.eig linalg.eigh
    linalg.eigvals linalg.eigvalsh linalg.svd linalg.qr linalg.cholesky linalg.lstsq
    linalg.matrix_rank linalg.multi_dot linalg.slogdet linalg.cond linalg.matrix_power
    """.split()
)
"""Dotted paths below ``numpy`` a reward may use (``np.linalg.norm`` is ``linalg.norm``).

Deliberately absent: ``random`` (rewards must be deterministic, or batched and per-row values
disagree), ``seterr``/``set_printoptions`` (process-wide state), and every file, memory and
library door listed in the module docstring."""

NUMPY_SUBMODULES = frozenset(path.split(".")[0] for path in NUMPY_ALLOWED if "." in path)

MATH_ALLOWED = frozenset(name for name in dir(math) if not name.startswith("_"))
"""All of ``math``: it computes with numbers and nothing else."""

TYPING_ALLOWED = frozenset(
    """
    Any Callable Dict Final FrozenSet Iterable Iterator List Literal Mapping MutableMapping
    Optional Sequence Set Tuple Union cast
    """.split()
)
"""Type names for annotations. Not ``get_type_hints`` and friends, which evaluate strings."""

MODULE_ALLOWED = {"numpy": NUMPY_ALLOWED, "math": MATH_ALLOWED, "typing": TYPING_ALLOWED}

SAFE_BUILTIN_NAMES = frozenset(
    """
    abs all any bool complex dict divmod enumerate filter float frozenset int isinstance iter len
    list map max min next pow print range repr reversed round set slice sorted str sum tuple zip
    ArithmeticError AssertionError Exception FloatingPointError IndexError KeyError LookupError
    OverflowError RuntimeError StopIteration TypeError ValueError ZeroDivisionError
    True False None
    """.split()
)
"""Builtins a reward may call. ``print`` is bound to a no-op: debugging prints are common in LLM
code and must neither fail nor flood the training log."""

FORBIDDEN_NAMES = {
    "exec": "running code from strings is not allowed",
    "eval": "running code from strings is not allowed",
    "compile": "running code from strings is not allowed",
    "open": "reward programs may not open files",
    "input": "reward programs may not read input",
    "breakpoint": "reward programs may not start a debugger",
    "getattr": "attribute access by name is not allowed; write the attribute out",
    "setattr": "attribute access by name is not allowed",
    "delattr": "attribute access by name is not allowed",
    "hasattr": "attribute access by name is not allowed",
    "globals": "reward programs may not inspect namespaces",
    "locals": "reward programs may not inspect namespaces",
    "vars": "reward programs may not inspect namespaces",
    "dir": "reward programs may not inspect namespaces",
    "type": "`type` is not available; use isinstance",
    "object": "`object` is not available to reward programs",
    "super": "classes are not allowed in reward programs",
    "memoryview": "raw memory access is not allowed",
    "bytearray": "raw memory access is not allowed",
    "exit": "reward programs may not stop the process",
    "quit": "reward programs may not stop the process",
    "help": "`help` is not available to reward programs",
    "id": "`id` is not available to reward programs",
    "hash": "`hash` is not available: it differs between processes",
}
"""Names rejected wherever they appear, with the reason given back to the author."""

FORBIDDEN_ATTRIBUTES = {
    "tofile": "writing arrays to files is not allowed",
    "dump": "writing arrays to files is not allowed",
    "dumps": "pickling is not allowed",
    "save": "writing files is not allowed",
    "savez": "writing files is not allowed",
    "savetxt": "writing files is not allowed",
    "load": "reading files is not allowed",
    "loadtxt": "reading files is not allowed",
    "fromfile": "reading files is not allowed",
    "memmap": "memory-mapping files is not allowed",
    "ctypes": "raw memory access is not allowed",
    "ctypeslib": "loading libraries is not allowed",
    "data": "raw memory access is not allowed",
    "base": "the buffer behind an input array is off limits",
    "flags": "array flags may not be changed",
    "setflags": "array flags may not be changed",
    "format": "str.format can reach attributes by name; use an f-string",
    "format_map": "str.format_map can reach attributes by name; use an f-string",
    "mro": "type introspection is not allowed",
    "f_back": "frame access is not allowed",
    "f_globals": "frame access is not allowed",
    "f_locals": "frame access is not allowed",
    "f_builtins": "frame access is not allowed",
    "f_code": "frame access is not allowed",
    "tb_frame": "frame access is not allowed",
    "tb_next": "frame access is not allowed",
    "gi_frame": "frame access is not allowed",
    "gi_code": "frame access is not allowed",
    "gi_yieldfrom": "frame access is not allowed",
    "cr_frame": "frame access is not allowed",
    "cr_code": "frame access is not allowed",
    "ag_frame": "frame access is not allowed",
    "ag_code": "frame access is not allowed",
    "co_code": "code objects are off limits",
    "co_consts": "code objects are off limits",
    "with_traceback": "tracebacks are off limits",
    "f2py": "building extensions is not allowed",
    "lib": "numpy.lib is off limits (it reaches raw memory and files)",
    "system": "running commands is not allowed",
    "popen": "running commands is not allowed",
}
"""Attribute names rejected on any value, because the validator cannot know a value's type."""
