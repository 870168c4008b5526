"""The firmware's step modules contain no float (ecu/firmware/__init__.py; docs/ARCHITECTURE.md, "Import rules").

`float_violations` reads a module's syntax tree and lists every construct
that makes or asks for a float:

* float (and complex) literals: 0.5, 1e3, 2j;
* true division `/` and `/=` (the firmware divides with `//` and shifts);
* a negative literal exponent (`2 ** -1` is 0.5);
* the builtins float(...) and complex(...), and the names used as a dtype
  (astype(float), dtype=float, map(float, ...));
* any use of the math module other than math.isqrt (math.sqrt, math.exp,
  math.pi, ...), however it is imported (import math as m, from math import);
* numpy functions and constants that produce floats (np.exp, np.log,
  np.sqrt, np.divide, np.true_divide, np.mean, np.linspace, np.sin/cos/tanh,
  np.linalg.*, np.random.*, np.pi, ...), numpy float scalar types
  (np.float64(...), np.float32), and float dtypes given by name or string
  (dtype=np.float64, dtype="f8", astype("float32"), np.asarray(x, float));
* the float-valued array methods .mean(), .std(), .var();
* star imports from math or numpy (they would hide any of the above).

Type annotations are not computations and are not inspected. The check is
on syntax, so it is paired with an import rule: a step module imports only
numpy, math (for isqrt), __future__, other step modules and integer constants
of calibration_q, so float work cannot be moved out of sight into a helper.
"""
from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import pytest

from ecu.firmware import STEP_MODULES

FIRMWARE = "ecu.firmware"
#: firmware modules that run at init only and may use floats
INIT_TIME_MODULES = {"__init__", "calibration_q"}
MATH_ALLOWED = {"isqrt"}

#: numpy callables and constants whose result is a float (or complex)
NUMPY_FLOAT_NAMES = {
    # exponentials, logarithms, roots, powers
    "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "logaddexp", "logaddexp2",
    "sqrt", "cbrt", "float_power", "reciprocal", "frexp", "ldexp", "modf", "spacing",
    "nextafter",
    # trigonometric and hyperbolic
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "asin", "acos", "atan",
    "atan2", "sinh", "cosh", "tanh", "arcsinh", "arccosh", "arctanh", "asinh", "acosh",
    "atanh", "hypot", "deg2rad", "rad2deg", "degrees", "radians", "sinc", "i0", "unwrap",
    # division and rounding to float
    "divide", "true_divide", "floor", "ceil", "trunc", "rint", "fix", "heaviside",
    # statistics
    "mean", "average", "std", "var", "median", "percentile", "quantile", "nanmean",
    "nanstd", "nanvar", "nanmedian", "nanpercentile", "nanquantile", "corrcoef", "cov",
    # float grids, interpolation, calculus, polynomials
    "linspace", "logspace", "geomspace", "interp", "gradient", "trapz", "trapezoid",
    "polyfit", "polyval", "roots", "hanning", "hamming", "blackman", "bartlett", "kaiser",
    # float scalar types and type helpers
    "float16", "float32", "float64", "float96", "float128", "float_", "double", "single",
    "half", "longdouble", "longfloat", "complex64", "complex128", "complex256", "complex_",
    "cdouble", "csingle", "clongdouble", "cfloat", "floating", "complexfloating", "finfo",
    # float constants
    "pi", "e", "euler_gamma", "inf", "Inf", "infty", "nan", "NaN", "NINF", "PINF",
    # float submodules
    "linalg", "random", "fft", "polynomial", "emath",
}
#: names of the float types when passed as a dtype (builtins and numpy attributes)
BUILTIN_FLOAT_TYPES = {"float", "complex"}
NUMPY_FLOAT_TYPES = {
    "float16", "float32", "float64", "float96", "float128", "float_", "double", "single",
    "half", "longdouble", "longfloat", "complex64", "complex128", "complex256", "complex_",
    "cdouble", "csingle", "clongdouble", "cfloat", "floating", "complexfloating",
}
#: float dtypes spelled as strings
FLOAT_DTYPE_STRINGS = {
    "float", "float16", "float32", "float64", "float96", "float128", "double", "single",
    "half", "longdouble", "complex", "complex64", "complex128", "complex256", "e", "f",
    "d", "g", "f2", "f4", "f8", "f16", "c8", "c16", "c32", "<f8", ">f8", "=f8", "<f4",
    ">f4", "=f4", "F", "D", "G",
}
#: array methods whose result is a float for integer arrays
FLOAT_METHODS = {"mean", "std", "var"}


def _is_negative_literal(node: ast.AST) -> bool:
    return (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub)
            and isinstance(node.operand, ast.Constant) and isinstance(node.operand.value, int)
            and not isinstance(node.operand.value, bool) and node.operand.value != 0)


class _FloatFinder(ast.NodeVisitor):
    def __init__(self) -> None:
        self.found: list[str] = []
        self.math_aliases: set[str] = set()  # import math [as m]
        self.math_names: set[str] = set()  # from math import sqrt [as s] (not isqrt)
        self.numpy_aliases: set[str] = set()  # import numpy [as np]
        self.numpy_names: set[str] = set()  # from numpy import exp, float64, ...
        self.float_type_names: set[str] = set(BUILTIN_FLOAT_TYPES)  # names bound to float types

    def report(self, node: ast.AST, what: str) -> None:
        self.found.append(f"line {getattr(node, 'lineno', '?')}: {what}")

    # -- imports ----------------------------------------------------------------
    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            bound = alias.asname or alias.name.split(".")[0]
            if alias.name == "math":
                self.math_aliases.add(bound)
            elif alias.name == "numpy":
                self.numpy_aliases.add(bound)
            elif alias.name.startswith("numpy."):
                sub = alias.name.split(".")[1]
                if sub in NUMPY_FLOAT_NAMES:
                    self.report(node, f"numpy float module import {alias.name}")
                elif alias.asname is None:
                    self.numpy_aliases.add("numpy")

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        module = node.module or ""
        if node.level == 0 and module == "math":
            for alias in node.names:
                if alias.name == "*":
                    self.report(node, "from math import *")
                elif alias.name not in MATH_ALLOWED:
                    self.math_names.add(alias.asname or alias.name)
        elif node.level == 0 and (module == "numpy" or module.startswith("numpy.")):
            sub = module.split(".")[1] if "." in module else None
            for alias in node.names:
                bound = alias.asname or alias.name
                if alias.name == "*":
                    self.report(node, f"from {module} import *")
                elif sub in NUMPY_FLOAT_NAMES:
                    self.report(node, f"numpy float module import from {module}")
                elif alias.name in NUMPY_FLOAT_NAMES:
                    self.numpy_names.add(bound)
                    if alias.name in NUMPY_FLOAT_TYPES:
                        self.float_type_names.add(bound)

    # -- annotations are not computations ------------------------------------------
    def visit_FunctionDef(self, node: ast.FunctionDef | ast.AsyncFunctionDef) -> None:
        for d in node.decorator_list:
            self.visit(d)
        a = node.args
        for default in a.defaults + [d for d in a.kw_defaults if d is not None]:
            self.visit(default)
        for stmt in node.body:
            self.visit(stmt)

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_AnnAssign(self, node: ast.AnnAssign) -> None:
        self.visit(node.target)
        if node.value is not None:
            self.visit(node.value)

    # -- literals and operators -------------------------------------------------------
    def visit_Constant(self, node: ast.Constant) -> None:
        if isinstance(node.value, float):
            self.report(node, f"float literal {node.value!r}")
        elif isinstance(node.value, complex):
            self.report(node, f"complex literal {node.value!r}")

    def visit_BinOp(self, node: ast.BinOp) -> None:
        if isinstance(node.op, ast.Div):
            self.report(node, "true division /")
        elif isinstance(node.op, ast.Pow) and _is_negative_literal(node.right):
            self.report(node, "negative exponent ** (a float result)")
        self.generic_visit(node)

    def visit_AugAssign(self, node: ast.AugAssign) -> None:
        if isinstance(node.op, ast.Div):
            self.report(node, "true division /=")
        self.generic_visit(node)

    # -- names: from-imported math/numpy float names, builtin float --------------------
    def visit_Name(self, node: ast.Name) -> None:
        if isinstance(node.ctx, ast.Load):
            if node.id in self.math_names:
                self.report(node, f"math function {node.id} (from math import)")
            elif node.id in self.numpy_names:
                self.report(node, f"numpy float function {node.id} (from numpy import)")

    def _float_dtype(self, node: ast.AST) -> str | None:
        """The float type a dtype-like expression names, or None."""
        if isinstance(node, ast.Name) and node.id in self.float_type_names:
            return node.id
        if (isinstance(node, ast.Attribute) and node.attr in NUMPY_FLOAT_TYPES
                and isinstance(node.value, ast.Name) and node.value.id in self.numpy_aliases):
            return f"{node.value.id}.{node.attr}"
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and node.value.strip() in FLOAT_DTYPE_STRINGS:
            return repr(node.value)
        return None

    def visit_Attribute(self, node: ast.Attribute) -> None:
        if isinstance(node.value, ast.Name):
            base = node.value.id
            if base in self.math_aliases and node.attr not in MATH_ALLOWED:
                self.report(node, f"math.{node.attr}")
            elif base in self.numpy_aliases and node.attr in NUMPY_FLOAT_NAMES:
                self.report(node, f"numpy float function or constant {base}.{node.attr}")
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        if isinstance(func, ast.Name) and func.id in BUILTIN_FLOAT_TYPES:
            self.report(node, f"call {func.id}(...)")
        elif isinstance(func, ast.Attribute) and func.attr in FLOAT_METHODS \
                and not (isinstance(func.value, ast.Name) and func.value.id in self.numpy_aliases):
            self.report(node, f"float-valued method .{func.attr}()")  # np.mean: visit_Attribute
        is_numpy_call = (isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name)
                         and func.value.id in self.numpy_aliases)
        is_dtype_method = isinstance(func, ast.Attribute) and func.attr in {"astype", "view"}
        # a float type as an argument: astype(float), np.zeros(3, np.float64), map(float, x)
        for arg in node.args:
            name = self._float_dtype(arg)
            if name is None:
                continue
            if not isinstance(arg, ast.Constant) or is_numpy_call or is_dtype_method:
                self.report(arg, f"float dtype {name} passed to a call")
        for kw in node.keywords:
            name = self._float_dtype(kw.value)
            if name is not None and (kw.arg == "dtype" or not isinstance(kw.value, ast.Constant)):
                self.report(kw.value, f"float dtype {name} ({kw.arg}=)")
        self.generic_visit(node)


def float_violations(source: str) -> list[str]:
    """Every float-making construct in a module's source, as 'line N: what'."""
    finder = _FloatFinder()
    finder.visit(ast.parse(source))
    return finder.found


def module_path(name: str) -> Path:
    spec = importlib.util.find_spec(f"{FIRMWARE}.{name}")
    assert spec is not None and spec.origin is not None, name
    return Path(spec.origin)


def imported_modules(source: str) -> list[str]:
    """Absolute names of every module a source imports."""
    names = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "relative imports are not used in ecu/"
            names.append(node.module or "")
    return names


# -- the firmware --------------------------------------------------------------------
def test_there_are_step_modules_to_check():
    assert len(STEP_MODULES) >= 10
    assert len(set(STEP_MODULES)) == len(STEP_MODULES)


@pytest.mark.parametrize("name", STEP_MODULES)
def test_step_module_has_no_float(name: str):
    assert float_violations(module_path(name).read_text()) == []


def test_every_firmware_module_is_a_step_module_or_init_time():
    """A new firmware module cannot escape the check by not being listed."""
    folder = module_path("controller").parent
    names = {p.stem for p in folder.glob("*.py")}
    assert names - INIT_TIME_MODULES == set(STEP_MODULES)


@pytest.mark.parametrize("name", STEP_MODULES)
def test_step_module_imports_only_step_modules_and_numpy(name: str):
    """So that no float work hides in a helper outside STEP_MODULES.

    The one exception: integer constants (UPPER_CASE names holding an int) from
    the init-time calibration_q, which are values, not code."""
    allowed = {"__future__", "numpy", "math"} | {f"{FIRMWARE}.{m}" for m in STEP_MODULES}
    allowed.add(FIRMWARE)  # `from ecu.firmware import mode`: a step module
    calibration = f"{FIRMWARE}.calibration_q"
    for node in ast.walk(ast.parse(module_path(name).read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == FIRMWARE:
            assert {a.name for a in node.names} <= set(STEP_MODULES), name
        if isinstance(node, ast.ImportFrom) and node.module == calibration:
            constants = importlib.import_module(calibration)
            for a in node.names:
                assert a.name.isupper(), f"{name} imports {a.name} from calibration_q"
                value = getattr(constants, a.name)
                assert type(value) is int, f"{name} imports {a.name} = {value!r}"
            allowed.add(calibration)
    assert set(imported_modules(module_path(name).read_text())) <= allowed


def test_the_init_time_module_is_seen_to_use_floats():
    """The checker has teeth on real code: calibration_q derives with floats."""
    found = float_violations(module_path("calibration_q").read_text())
    assert any("float literal" in v for v in found)
    assert any("true division" in v for v in found)
    assert any("math.sqrt" in v for v in found)
    assert any("np.exp" in v for v in found)


# -- each rule catches a planted snippet -------------------------------------------
PLANTED = [
    ("x = y * 0.5", "float literal"),
    ("x = 1e3", "float literal"),
    ("x = 2 * 1.0", "float literal"),
    ("x = 3j", "complex literal"),
    ("x = a / b", "true division /"),
    ("x = (a + 1) / 2", "true division /"),
    ("a /= 2", "true division /="),
    ("x = 2 ** -1", "negative exponent"),
    ("x = float(a)", "call float"),
    ("x = complex(a, b)", "call complex"),
    ("x = list(map(float, xs))", "float dtype float"),
    ("import numpy as np\nx = np.exp(a)", "np.exp"),
    ("import numpy as np\nx = np.log(a)", "np.log"),
    ("import numpy as np\nx = np.sqrt(a)", "np.sqrt"),
    ("import numpy as np\nx = np.float64(a)", "np.float64"),
    ("import numpy as np\nx = np.float32", "np.float32"),
    ("import numpy as np\nnp.divide(a, b, out=c)", "np.divide"),
    ("import numpy as np\nnp.true_divide(a, b, out=c)", "np.true_divide"),
    ("import numpy as np\nx = np.mean(a)", "np.mean"),
    ("import numpy as np\nx = np.linspace(0, 1, 5)", "np.linspace"),
    ("import numpy as np\nx = np.sin(a)", "np.sin"),
    ("import numpy as np\nx = np.cos(a)", "np.cos"),
    ("import numpy as np\nx = np.tanh(a)", "np.tanh"),
    ("import numpy as np\nx = np.pi * a", "np.pi"),
    ("import numpy as np\nx = np.linalg.norm(a)", "np.linalg"),
    ("import numpy as np\nx = np.random.normal()", "np.random"),
    ("import numpy\nx = numpy.exp(a)", "numpy.exp"),
    ("import numpy as xp\nx = xp.exp(a)", "xp.exp"),
    ("from numpy import exp\nx = exp(a)", "numpy float function exp"),
    ("from numpy import float64 as F\nx = np.zeros(3, dtype=F)", "float dtype F"),
    ("from numpy import *", "from numpy import *"),
    ("from numpy.linalg import norm", "numpy float module"),
    ("import numpy as np\nx = np.zeros(3, dtype=float)", "float dtype float (dtype=)"),
    ("import numpy as np\nx = np.zeros(3, dtype=np.float64)", "float dtype np.float64 (dtype=)"),
    ("import numpy as np\nx = np.zeros(3, dtype='f8')", "float dtype 'f8' (dtype=)"),
    ("import numpy as np\nx = np.zeros(3, float)", "float dtype float passed"),
    ("import numpy as np\nx = np.asarray(a, dtype=float)", "float dtype float (dtype=)"),
    ("import numpy as np\nx = np.asarray(a, np.float64)", "float dtype np.float64 passed"),
    ("import numpy as np\nx = np.array(a, 'float32')", "float dtype 'float32' passed"),
    ("x = a.astype(float)", "float dtype float passed"),
    ("import numpy as np\nx = a.astype(np.float32)", "float dtype np.float32 passed"),
    ("x = a.astype('float64')", "float dtype 'float64' passed"),
    ("x = a.mean()", "float-valued method .mean()"),
    ("x = a.std()", "float-valued method .std()"),
    ("import math\nx = math.sqrt(a)", "math.sqrt"),
    ("import math\nx = math.exp(a)", "math.exp"),
    ("import math\nx = math.floor(a)", "math.floor"),
    ("import math\nx = 2 * math.pi", "math.pi"),
    ("import math as m\nx = m.log(a)", "math.log"),
    ("from math import sqrt\nx = sqrt(a)", "math function sqrt"),
    ("from math import isqrt, exp as e\nx = e(a)", "math function e"),
    ("from math import *", "from math import *"),
    ("def f(a):\n    return a * 0.5", "float literal"),
    ("def f(a=0.5):\n    return a", "float literal"),
    ("lam = lambda a: a / 2", "true division /"),
]


@pytest.mark.parametrize("source, expected", PLANTED, ids=[p[0] for p in PLANTED])
def test_each_rule_catches_a_planted_float(source: str, expected: str):
    found = float_violations(source)
    assert found, source
    assert any(expected in v for v in found), found


def test_violations_carry_their_line():
    assert float_violations("a = 1\nb = a / 2\nc = 0.25\n") == [
        "line 2: true division /", "line 3: float literal 0.25"]


INTEGER_CODE = [
    "x = a // b",
    "a //= 2",
    "x = a >> 3",
    "x = (a * b + (1 << 14)) >> 15",
    "x = a % b",
    "x = 2 ** 15",
    "x = -(1 << 31)",
    "x = divmod(a, b)",
    "x = int(a)",
    "x = round(a)",
    "import math\nx = math.isqrt(a)",
    "from math import isqrt\nx = isqrt(a)",
    "import math",
    "import numpy as np\nx = np.zeros(3, dtype=np.int64)",
    "import numpy as np\nx = np.zeros((2, 3), np.int64)",
    "import numpy as np\nx = np.asarray(a, dtype=np.int64)",
    "x = a.astype('int64')",
    "import numpy as np\nnp.floor_divide(a, b, out=c)",
    "import numpy as np\nnp.right_shift(a, 15, out=a)",
    "import numpy as np\nnp.multiply(a, b, out=c)",
    "import numpy as np\nnp.minimum(a, 7, out=a)",
    "import numpy as np\nx = int(np.dot(a, b))",
    "import numpy as np\nnp.take(lut, idx, out=o, mode='clip')",
    "def f(x: float) -> float:\n    return x",  # annotations only
    "x: float = 3",
    "x = 'e'",  # a string, not a dtype
    "x = f(a, 'f')",
    "x = a.mean",  # attribute, not called
    "x = 0",
    "x = True",
]


@pytest.mark.parametrize("source", INTEGER_CODE)
def test_integer_code_passes(source: str):
    assert float_violations(source) == []
