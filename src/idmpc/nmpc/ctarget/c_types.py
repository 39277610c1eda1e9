"""The C side of the translation: the types numba's subset has, their C spelling, and
the C helpers every translated module starts with (Python's rounding of ``%`` and ``//``,
its ``min``/``max`` on ties, integer powers by squaring as numba's, the array views)."""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass

from idmpc.errors import UnsupportedError

__all__ = ["BOOL", "F64", "HELPERS", "I64", "TYPES", "ArrayType", "TranslationError", "TupleType",
           "c_literal",
           "c_type", "join_types", "literal_type", "local_name"]


class TranslationError(UnsupportedError):
    """The kernel uses a construct the C translator does not write."""


@dataclass(frozen=True)
class ArrayType:
    """A float64 ("f") or int64 ("i") array of ``ndim`` dimensions (a C-order view).

    ``shape``: the dimensions known when the code is generated (an int, or None for one
    known only at run time; empty: none known). A view cut from a flat buffer with
    constant sizes (the plant's NX, NU, …) has them, and its index arithmetic is then
    constant — what lets the C compiler unroll and vectorize the small loops.
    """

    kind: str
    ndim: int
    shape: tuple = ()

    def dim(self, d: int):
        """Dimension ``d`` if known, else None."""
        return self.shape[d] if self.shape else None


@dataclass(frozen=True)
class TupleType:
    """A tuple of scalars and arrays (its items' types)."""

    items: tuple


F64, I64, BOOL = "f64", "i64", "bool"
_SCALAR_C = {F64: "double", I64: "int64_t", BOOL: "bool"}

# names a C local may not take: keywords, and the functions and macros the C uses
RESERVED = frozenset("""auto break case char const continue default do double else enum extern float for
goto if inline int long register restrict return short signed sizeof static struct switch typedef union
unsigned void volatile while bool true false sqrt fabs sin cos tan asin acos atan atan2 sinh cosh tanh
asinh acosh atanh exp expm1 log log1p log2 log10 pow floor ceil hypot copysign erf isfinite isnan
INFINITY NAN main fmod llabs""".split())

MATH1 = {"sqrt": "sqrt", "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos",
          "atan": "atan", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "asinh": "asinh", "acosh": "acosh",
          "atanh": "atanh", "exp": "exp", "expm1": "expm1", "log": "log", "log1p": "log1p", "log2": "log2",
          "log10": "log10", "erf": "erf", "fabs": "fabs"}
MATH2 = {"atan2": "atan2", "hypot": "hypot", "copysign": "copysign", "pow": "pow"}
CONSTS = {"pi": math.pi, "inf": math.inf, "e": math.e, "nan": math.nan}

BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}
CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


def c_type(t) -> str:
    """The C type of a scalar or array type (tuples are generated structs)."""
    if isinstance(t, ArrayType):
        return "idmpc_fa" if t.kind == "f" else "idmpc_ia"
    return _SCALAR_C[t]


def join_types(a, b, where: str):
    if a is None or a == b:
        return b
    if b is None:
        return a
    scalars = (BOOL, I64, F64)
    if a in scalars and b in scalars:
        return scalars[max(scalars.index(a), scalars.index(b))]
    if isinstance(a, ArrayType) and isinstance(b, ArrayType) and (a.kind, a.ndim) == (b.kind, b.ndim):
        # (one name for views of different known sizes: only the sizes both share stay known)
        shape = tuple(x if x == y else None for x, y in zip(a.shape or (None,) * a.ndim,
                                                            b.shape or (None,) * b.ndim, strict=True))
        return ArrayType(a.kind, a.ndim, shape if any(d is not None for d in shape) else ())
    if isinstance(a, TupleType) and isinstance(b, TupleType) and len(a.items) == len(b.items):
        return TupleType(tuple(join_types(x, y, where) for x, y in zip(a.items, b.items, strict=True)))
    raise TranslationError(f"{where}: a name holds both {a} and {b}; the C translation needs one type")


def c_literal(v) -> str:
    """A Python number as a C literal (floats round-trip exactly)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return f"INT64_C({v})"
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    s = repr(float(v))
    return s if any(ch in s for ch in ".en") else s + ".0"


def literal_type(v):
    if isinstance(v, bool):
        return BOOL
    if isinstance(v, int):
        return I64
    if isinstance(v, float):
        return F64
    return None



def local_name(name: str) -> str:
    return f"{name}_" if name in RESERVED or name.startswith("idmpc_") else name


#: The array views (TYPES) and the helpers (HELPERS) every translation uses: Python's
#: rounding of % and //, its min/max on ties, integer powers by squaring (as numba's).
TYPES = r"""#ifndef idmpc_VIEWS_H   /* (renamed with the library: each has its own views) */
#define idmpc_VIEWS_H
#include <stdbool.h>
#include <stdint.h>

typedef struct { double *d; int64_t n[3]; } idmpc_fa;    /* a float64 view, C order */
typedef struct { int64_t *d; int64_t n[3]; } idmpc_ia;   /* an int64 view, C order */
#endif
"""

HELPERS = r"""#include <math.h>

static inline double idmpc_min_f(double a, double b) { return b < a ? b : a; }
static inline double idmpc_max_f(double a, double b) { return b > a ? b : a; }
static inline int64_t idmpc_min_i(int64_t a, int64_t b) { return b < a ? b : a; }
static inline int64_t idmpc_max_i(int64_t a, int64_t b) { return b > a ? b : a; }
static inline int64_t idmpc_abs_i(int64_t a) { return a < 0 ? -a : a; }
static inline double idmpc_mod_f(double a, double b)
{
    double r = fmod(a, b);
    if (r != 0.0 && ((r < 0.0) != (b < 0.0))) r += b;
    return r;
}
static inline int64_t idmpc_mod_i(int64_t a, int64_t b)
{
    int64_t r = a % b;
    if (r != 0 && ((r < 0) != (b < 0))) r += b;
    return r;
}
static inline int64_t idmpc_floordiv(int64_t a, int64_t b)
{
    int64_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) q -= 1;
    return q;
}
static inline double idmpc_powi_f(double x, int64_t n)
{
    double r = 1.0, b = x;
    int64_t e = n < 0 ? -n : n;
    while (e) { if (e & 1) r *= b; b *= b; e >>= 1; }
    return n < 0 ? 1.0 / r : r;
}
static inline int64_t idmpc_powi_i(int64_t x, int64_t n)
{
    int64_t r = 1, b = x;
    while (n > 0) { if (n & 1) r *= b; b *= b; n >>= 1; }
    return r;
}
"""
