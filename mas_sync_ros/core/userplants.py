"""
User plants: a scenario's ``plant`` entry (built-in name or user ``A, B, f``) made a Plant.

``f`` is a list of expressions in ``x[k]`` (parsed, checked, compiled once, vectorized over
agents) or a ``module:function`` reference; either is called once on probe states before a
run uses it (:func:`check_function`).
"""

from __future__ import annotations

import ast
import importlib
from typing import Dict, Sequence

import numpy as np

from .errors import ScenarioError
from .plants import BUILTIN_PLANTS, check_state_labels, joints_from_spec, Plant, StateFunction
from .schema import validate_plant

#: Names an ``f`` expression in a scenario file may use besides ``x``.
EXPRESSION_FUNCTIONS: Dict[str, object] = {
    'sin': np.sin, 'cos': np.cos, 'tan': np.tan, 'exp': np.exp, 'log': np.log,
    'sqrt': np.sqrt, 'tanh': np.tanh, 'arctan': np.arctan, 'abs': np.abs,
    'sign': np.sign, 'pi': np.pi, 'minimum': np.minimum, 'maximum': np.maximum,
}

#: Longest ``f`` expression accepted, [characters].
MAX_EXPRESSION_CHARS = 4000
#: Deepest nesting of operations accepted in an ``f`` expression.
MAX_EXPRESSION_DEPTH = 64
#: Largest state dimension of a user plant (the gain design is cubic in it).
MAX_STATE_DIM = 64
#: Operators an ``f`` expression may use (all on floats, each O(1) per element).
_BINARY_OPERATORS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.Mod, ast.FloorDiv)
_UNARY_OPERATORS = (ast.UAdd, ast.USub)
_ALLOWED_TEXT = ('only arithmetic (+ - * / ** % //), x[k] and '
                 + ', '.join(sorted(EXPRESSION_FUNCTIONS)))


def _short(expr: str) -> str:
    """Quote an expression for an error message, cut to 60 characters."""
    return repr(expr if len(expr) <= 60 else expr[:57] + '...')


def _expression_depth(tree: ast.AST) -> int:
    """Nesting depth of an expression tree, counted without recursion."""
    deepest = 0
    stack = [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    return deepest


class _FloatConstants(ast.NodeTransformer):
    """Make every numeric constant but an index of ``x`` a float."""

    def visit_Subscript(self, node: ast.Subscript) -> ast.Subscript:  # noqa: N802 - ast API
        return node  # checked: x[<int literal>], kept as it is

    def visit_Constant(self, node: ast.Constant) -> ast.Constant:  # noqa: N802 - ast API
        return ast.copy_location(ast.Constant(value=float(node.value)), node)


def _parse_expression(expr: str, n: int, where: str) -> ast.Expression:
    """
    Parse and check one ``f`` expression, in bounded time and memory.

    Anything but float arithmetic, ``x[k]`` with a literal ``0 <= k < n`` and the functions
    of :data:`EXPRESSION_FUNCTIONS` is refused; so are expressions longer than
    :data:`MAX_EXPRESSION_CHARS` or nested deeper than :data:`MAX_EXPRESSION_DEPTH`.  Integer
    constants become floats, so no operation can build an unbounded Python integer
    (``9**9**9**9`` overflows at once instead of running for ever).
    """
    if len(expr) > MAX_EXPRESSION_CHARS:
        raise ScenarioError(f'{where}: expression longer than {MAX_EXPRESSION_CHARS} '
                            'characters; refusing it')
    try:
        tree = ast.parse(expr, mode='eval')
    except SyntaxError as exc:
        raise ScenarioError(f'{where}: cannot parse {_short(expr)}: {exc.msg}') from None
    except (RecursionError, MemoryError, ValueError):
        raise ScenarioError(f'{where}: expression nested too deeply or too large to parse; '
                            'refusing it') from None
    if _expression_depth(tree) > MAX_EXPRESSION_DEPTH:
        raise ScenarioError(f'{where}: expression nested deeper than {MAX_EXPRESSION_DEPTH} '
                            'levels; refusing it')
    allowed = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Name, ast.Load,
               ast.Constant, ast.Subscript) + _BINARY_OPERATORS + _UNARY_OPERATORS
    for node in ast.walk(tree):
        if not isinstance(node, allowed):
            raise ScenarioError(f'{where}: {_short(expr)} uses {type(node).__name__}, which is '
                                f'not allowed ({_ALLOWED_TEXT})')
        if isinstance(node, ast.Name) and node.id != 'x' and node.id not in EXPRESSION_FUNCTIONS:
            raise ScenarioError(f'{where}: unknown name {node.id!r} in {_short(expr)}')
        if isinstance(node, ast.Constant) and (
                isinstance(node.value, bool) or not isinstance(node.value, (int, float))):
            raise ScenarioError(f'{where}: only numeric constants are allowed in {_short(expr)}')
        if isinstance(node, ast.Constant) and isinstance(node.value, int):
            try:
                float(node.value)
            except OverflowError:
                raise ScenarioError(f'{where}: constant too large in {_short(expr)}') from None
        if isinstance(node, ast.Subscript):
            index = node.slice
            if not (isinstance(node.value, ast.Name) and node.value.id == 'x'
                    and isinstance(index, ast.Constant) and type(index.value) is int):
                raise ScenarioError(f'{where}: only x[k] with a literal integer k may be '
                                    f'indexed in {_short(expr)}')
            if not 0 <= index.value < n:
                raise ScenarioError(f'{where}: x[{index.value}] indexes x beyond x[0] .. '
                                    f'x[{n - 1}]')
        if isinstance(node, ast.Call) and (
                node.keywords or not isinstance(node.func, ast.Name)
                or node.func.id in ('x', 'pi')):  # other unknown names: refused as names
            raise ScenarioError(f'{where}: only calls of '
                                f'{", ".join(sorted(set(EXPRESSION_FUNCTIONS) - {"pi"}))} '
                                f'with positional arguments are allowed in {_short(expr)}')
        if isinstance(node, ast.Call) and node.func.id in EXPRESSION_FUNCTIONS:
            # A ufunc's extra positional argument is its output array: sin(x[0], x[1])
            # would write into the state.
            arity = EXPRESSION_FUNCTIONS[node.func.id].nin
            if len(node.args) != arity:
                raise ScenarioError(f'{where}: {node.func.id} takes {arity} argument'
                                    f'{"s" if arity > 1 else ""}, {len(node.args)} given in '
                                    f'{_short(expr)}')
    return ast.fix_missing_locations(_FloatConstants().visit(tree))


def expression_function(exprs: Sequence[str], n: int, where: str = 'plant.f') -> StateFunction:
    """Build a vectorized ``f`` from one expression per state, in ``x[0] .. x[n-1]``."""
    if isinstance(exprs, str) or not isinstance(exprs, Sequence) or len(exprs) != n:
        raise ScenarioError(f'{where}: need a list of {n} expressions (one per state)')
    codes = []
    for k, expr in enumerate(exprs):
        if isinstance(expr, bool) or not isinstance(expr, (str, int, float)):
            raise ScenarioError(f'{where}[{k}]: must be an expression (a string), got '
                                f'{type(expr).__name__}')
        tree = _parse_expression(str(expr), n, f'{where}[{k}]')
        codes.append(compile(tree, f'<{where}[{k}]>', 'eval'))

    def f(x: np.ndarray) -> np.ndarray:
        cols = x.T
        env = {'__builtins__': {}, 'x': cols, **EXPRESSION_FUNCTIONS}
        out = np.empty_like(x)
        for k, code in enumerate(codes):
            out[:, k] = eval(code, env)  # noqa: S307 - AST checked above
        return out

    # Fail now, not mid-run, if an expression cannot be evaluated (constants are the same at
    # every state, so an overflowing constant part fails here).
    try:
        with np.errstate(all='ignore'):
            probe = f(np.zeros((1, n)))
    except OverflowError:
        raise ScenarioError(f'{where}: evaluating at x = 0 overflows (a constant part of an '
                            'expression is too large for a float)') from None
    except Exception as exc:  # noqa: BLE001 - report any evaluation failure clearly
        raise ScenarioError(f'{where}: evaluating at x = 0 failed: {exc}') from None
    if probe.shape != (1, n):
        raise ScenarioError(f'{where}: expressions must give one value per state')
    return f


def expressions_use_state(exprs: Sequence[str], n: int, where: str = 'plant.f') -> bool:
    """Whether any of the expressions of ``f`` reads the state ``x`` (a constant f does not)."""
    return any(isinstance(node, ast.Name) and node.id == 'x'
               for k, expr in enumerate(exprs)
               for node in ast.walk(_parse_expression(str(expr), n, f'{where}[{k}]')))


def imported_function(ref: str, where: str = 'plant.f') -> StateFunction:
    """Import ``package.module:function`` as ``f`` (it receives ``x`` of shape ``(M, n)``)."""
    if not isinstance(ref, str) or ':' not in ref:
        raise ScenarioError(f'{where}: {ref!r} is not of the form module:function')
    module_name, func_name = ref.split(':', 1)
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ScenarioError(f'{where}: cannot import module {module_name!r}: {exc}') from None
    func = getattr(module, func_name, None)
    if not callable(func):
        raise ScenarioError(f'{where}: {module_name!r} has no function {func_name!r}')
    return func


def plant_from_spec(spec: object) -> Plant:
    """
    Build a plant from a scenario's ``plant`` entry (checked against the scenario schema).

    ``spec`` is a built-in name (``'manipulator'``, ``'motor'``), a mapping
    ``{name: motor, params: {...}}``, or a user plant
    ``{name, A, B, f, state_labels?, joints?, lipschitz?}`` where ``f`` is a list of
    expressions in ``x[k]`` or a ``module:function`` reference.
    """
    spec = validate_plant(spec)
    if 'A' not in spec:
        return BUILTIN_PLANTS[spec['name']](**spec['params'])
    A = np.array(spec['A'], dtype=float)
    if A.shape[0] != A.shape[1]:
        raise ScenarioError(f'plant.A: must be a square matrix, got shape {A.shape}')
    n = A.shape[0]
    if n > MAX_STATE_DIM:
        raise ScenarioError(f'plant.A: at most {MAX_STATE_DIM} states, got {n}')
    if isinstance(spec['f'], str):
        f = imported_function(spec['f'])
        check_function(f, n, f'plant.f: {spec["f"]}')
    else:
        f = expression_function(spec['f'], n)
        check_function(f, n, 'plant.f')
    labels = spec.get('state_labels') or [f'x{k + 1}' for k in range(n)]
    check_state_labels(labels)
    joints = None if spec.get('joints') is None else joints_from_spec(spec['joints'], labels)
    lipschitz = spec.get('lipschitz')
    if lipschitz is None and not isinstance(spec['f'], str) \
            and not expressions_use_state(spec['f'], n):
        lipschitz = 0.0  # f = 0 or constant: |f(x) - f(y)| = 0 for all x, y (Assumption 2)
    return Plant(name=spec['name'], A=A, B=np.array(spec['B'], dtype=float), f=f,
                 state_labels=tuple(labels), joints=joints, lipschitz=lipschitz,
                 description=spec['description'])


#: Rows of the probe states ``check_function`` calls ``f`` with (the leader's one row, and
#: several agents).
PROBE_ROWS = (1, 3)


def check_function(f: StateFunction, n: int, where: str) -> None:
    """
    Check a user's ``f`` once, on probe states, before any run uses it.

    ``f`` is called as the simulator and the nodes call it: states of shape ``(M, n)``
    (``M`` in :data:`PROBE_ROWS`), values in [-1, 1].  It must return a real array of the
    same shape, finite there, and leave its argument as it was (the simulator passes views
    of its state: a function that writes into ``x`` would change the run's states).

    Raises
    ------
    ScenarioError
        ``where``: what the function did, in one line.

    """
    for rows in PROBE_ROWS:
        x = np.linspace(-1.0, 1.0, rows * n).reshape(rows, n)
        before = x.copy()
        try:
            with np.errstate(all='ignore'):
                out = np.asarray(f(x))
        except Exception as exc:  # noqa: BLE001 - the user's code: any failure, one line
            raise ScenarioError(f'{where}: failed on a probe state of shape {x.shape}: '
                                f'{type(exc).__name__}: {exc}'.splitlines()[0]) from None
        if not np.array_equal(x, before):
            raise ScenarioError(f'{where}: writes into its argument x (a state of shape '
                                f'{x.shape}); return a new array')
        if out.shape != x.shape:
            raise ScenarioError(f'{where}: returns shape {out.shape} for states of shape '
                                f'{x.shape}; it must return one value per state and agent')
        if out.dtype.kind not in 'fiu':
            raise ScenarioError(f'{where}: returns {out.dtype} values; it must return real '
                                'numbers')
        if not np.all(np.isfinite(out)):
            raise ScenarioError(f'{where}: returns a value that is not finite on a probe '
                                f'state of shape {x.shape} (values in [-1, 1])')
