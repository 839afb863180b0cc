"""Keyword arguments checked against what a callable takes, before it is called.

:func:`check_arguments` compares a mapping of keyword arguments with a function's (or a class's) signature:

- **names**: a name the callable does not take is refused, with the names it does take. A class whose
  ``__init__`` passes ``**kwargs`` on is followed up its method resolution order, so SACfD's keywords include
  SAC's and a ManiSkill task's include ``BaseEnv``'s;
- **types**: each value against the parameter's annotation (``int``, ``float``, ``Optional``, ``Union``,
  ``Literal``, ``list[...]``, ``tuple[...]``, ``dict[...]``, ``Sequence``, callables, classes). A YAML list is
  taken for a tuple (YAML has none), an ``int`` for a ``float``; a ``bool`` is never taken for a number. An
  annotation that cannot be resolved at run time is not checked;
- **ranges**: a number against :data:`BOUNDS`, by parameter name (``batch_size`` > 0, ``gamma`` in [0, 1], ...);
- **choices**: a value against a ``choices`` mapping the caller gives (a ``str`` parameter with a fixed set of
  names).

The error, :class:`ArgumentError`, names where the value came from, the key, the value and what was expected::

    check_arguments(GAILSAC.__init__, {"batch_size": "abc"}, where="hyperparams")
    # ArgumentError: hyperparams.batch_size: expected int, got 'abc' (str)

Nothing is imported here from the rest of the package: each boundary (the zoo config, the algorithms'
constructors) says what it checks against.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import inspect
import math
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Optional, Union


class ArgumentError(TypeError, ValueError):
    """A keyword argument that the callable would not take: an unknown name, a wrong type, a value out of range.

    Both a ``TypeError`` and a ``ValueError``, so that either ``except`` catches it."""


@dataclasses.dataclass(frozen=True)
class Bound:
    """The range a number must lie in; an open end excludes its value."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def __str__(self) -> str:
        if self.high == math.inf:
            return f"a number {'>' if self.low_open else '>='} {self.low:g}"
        if self.low == -math.inf:
            return f"a number {'<' if self.high_open else '<='} {self.high:g}"
        return (f"a number in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}"
                f"{')' if self.high_open else ']'}")


POSITIVE = Bound(0.0, low_open=True)
NON_NEGATIVE = Bound(0.0)
UNIT = Bound(0.0, 1.0)

#: parameter name -> the range its numbers must lie in, wherever it appears (SB3's names and the project's)
BOUNDS: dict[str, Bound] = {
    **{name: POSITIVE for name in (
        "learning_rate", "disc_learning_rate", "batch_size", "disc_batch_size", "bc_batch_size", "buffer_size",
        "generated_buffer_size", "target_update_interval", "stats_window_size", "n_points", "width", "n_heads",
        "camera_size", "lr", "n_updates", "n_envs", "n_timesteps", "growth_steps")},
    **{name: NON_NEGATIVE for name in (
        "learning_starts", "disc_weight_decay", "weight_decay", "bc_coef", "bc_coef_final", "bc_encoder_coef",
        "std_loss_coef", "self_imitation_start", "stable_steps", "flat_tokens", "robot_init_qpos_noise",
        "n_disc_updates",  # 0: D off
        "execution_noise", "verbose")},
    "gamma": UNIT,
    "tau": Bound(0.0, 1.0, low_open=True),
    "demo_ratio": UNIT,
    "gradient_steps": Bound(-1.0),  # SB3: -1 is "as many as env steps were taken"
    "sde_sample_freq": Bound(-1.0),
}


# --- what a callable takes ---------------------------------------------------------------

def _owner(func: Callable[..., Any]) -> Optional[type]:
    """The class whose ``__init__`` ``func`` is, when it is one."""
    if isinstance(func, type):
        return func
    qualname = getattr(func, "__qualname__", "")
    if not qualname.endswith(".__init__"):
        return None
    module = inspect.getmodule(func)
    owner: Any = module
    for part in qualname.split(".")[:-1]:
        owner = getattr(owner, part, None)
    return owner if isinstance(owner, type) else None


def _resolve(annotation: Any, func: Callable[..., Any]) -> Any:
    """A parameter's annotation as an object; a string that does not evaluate is :data:`typing.Any`."""
    if not isinstance(annotation, str):
        return annotation
    namespace = dict(vars(typing))
    namespace.update(getattr(inspect.unwrap(func), "__globals__", {}))
    try:
        return eval(annotation, namespace)  # noqa: S307 - the callable's own annotation, in its own module
    except Exception:  # names imported only for type checkers
        return Any


def accepted(func: Callable[..., Any], skip: Iterable[str] = ("self",)) -> tuple[dict[str, Any], bool]:
    """The keyword parameters of ``func`` (name -> resolved annotation), and whether it takes any keyword.

    A class (or its ``__init__``) whose ``__init__`` takes ``**kwargs`` gets the keywords of the next
    ``__init__`` up its MRO too, until one takes no ``**kwargs``; a plain function with ``**kwargs`` takes any.
    """
    skipped = set(skip)
    owner = _owner(func)
    chain = [func] if owner is None else [c.__dict__["__init__"] for c in owner.__mro__ if "__init__" in c.__dict__]
    params: dict[str, Any] = {}
    for f in chain:
        open_ended = False
        for name, p in inspect.signature(f).parameters.items():
            if p.kind is p.VAR_KEYWORD:
                open_ended = True
            elif p.kind is not p.VAR_POSITIONAL and name not in skipped and name not in params:
                params[name] = _resolve(p.annotation, f) if p.annotation is not p.empty else Any
        if not open_ended:
            return params, False
        if owner is None or f is object.__init__:
            return params, True
    return params, True


# --- types -------------------------------------------------------------------------------

_NUMBER = (int, float)


def matches(value: Any, annotation: Any) -> bool:
    """Whether ``value`` fits ``annotation`` (see the module docstring for what each form takes)."""
    if annotation is Any or annotation is inspect.Parameter.empty or isinstance(annotation, (str, typing.TypeVar)):
        return True
    if annotation is None or annotation is type(None):
        return value is None
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Union or origin is types.UnionType:
        return any(matches(value, a) for a in args)
    if origin is typing.Literal:
        return any(value == a and type(value) is type(a) for a in args)
    if annotation is float:
        return isinstance(value, _NUMBER) and not isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is bool:
        return isinstance(value, bool)
    if origin in (list, collections.abc.Sequence, collections.abc.MutableSequence):
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            return False
        return not args or all(matches(v, args[0]) for v in value)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(matches(v, args[0]) for v in value)
        return not args or (len(value) == len(args) and all(matches(v, a) for v, a in zip(value, args)))
    if origin in (dict, collections.abc.Mapping):
        if not isinstance(value, Mapping):
            return False
        return not args or all(matches(k, args[0]) and matches(v, args[1]) for k, v in value.items())
    if origin is collections.abc.Callable or annotation is collections.abc.Callable:
        return callable(value)
    if origin is type:
        return isinstance(value, type) and (not args or not isinstance(args[0], type) or issubclass(value, args[0]))
    if isinstance(annotation, type):
        return isinstance(value, annotation)
    return True  # a form not covered here (a Protocol, a NewType...) is not checked


def describe(annotation: Any) -> str:
    """``annotation`` as an error message says it: ``int``, ``float or 'auto'``, ``list of int``..."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is None or annotation is type(None):
        return "None"
    if origin is Union or origin is types.UnionType:
        return " or ".join(describe(a) for a in args)
    if origin is typing.Literal:
        return " or ".join(repr(a) for a in args)
    if origin in (list, collections.abc.Sequence, collections.abc.MutableSequence):
        return f"a list of {describe(args[0])}" if args else "a list"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {describe(args[0])}"
        return f"a list [{', '.join(describe(a) for a in args)}]" if args else "a list"
    if origin in (dict, collections.abc.Mapping):
        return "a mapping"
    if origin is collections.abc.Callable or annotation is collections.abc.Callable:
        return "a callable"
    if origin is type:
        return f"a class ({describe(args[0])})" if args else "a class"
    return getattr(annotation, "__name__", str(annotation))


def _number(text: str) -> Optional[float]:
    try:
        return float(text)
    except ValueError:
        return None


def _shown(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


# --- the check ---------------------------------------------------------------------------

def check_value(key: str, value: Any, annotation: Any = Any, bounds: Mapping[str, Bound] = BOUNDS,
                choices: Optional[Iterable[Any]] = None) -> None:
    """One value: its type, then its range (by the last part of ``key``), then its choices.

    :raises ArgumentError: naming ``key``
    """
    if not matches(value, annotation):
        hint = ""
        number = _number(value) if isinstance(value, str) else None
        if number is not None and matches(number, annotation):
            hint = " (a number in quotes, or YAML's reading of a form such as 5e-4 as text: write 5.0e-4)"
        raise ArgumentError(f"{key}: expected {describe(annotation)}, got {_shown(value)}{hint}")
    name = key.rsplit(".", 1)[-1]
    bound = bounds.get(name)
    numbers = value if isinstance(value, (list, tuple)) else [value]
    if bound is not None:
        for v in numbers:
            if isinstance(v, _NUMBER) and not isinstance(v, bool) and v not in bound:
                raise ArgumentError(f"{key}: expected {bound}, got {v!r}")
    if choices is not None:
        allowed = list(choices)
        for v in numbers:  # a name, or the names in a list such as train_freq's [8, "episode"]
            if isinstance(v, str) and v not in allowed:
                raise ArgumentError(f"{key}: expected one of {allowed}, got {v!r}")


def check_arguments(func: Callable[..., Any], values: Mapping[str, Any], where: str = "",
                    skip: Iterable[str] = ("self",), bounds: Mapping[str, Bound] = BOUNDS,
                    choices: Optional[Mapping[str, Iterable[Any]]] = None) -> None:
    """Every keyword in ``values`` against what ``func`` takes (see the module docstring).

    :param where: what the keys are read from, put before each key in an error (``"hyperparams"``)
    :param skip: parameters that ``values`` may not set (filled by the caller: ``self``, spaces...)
    :raises ArgumentError: at the first bad key
    """
    params, open_ended = accepted(func, skip)
    prefix = f"{where}." if where else ""
    for key, value in values.items():
        if key not in params and not open_ended:
            raise ArgumentError(f"{prefix}{key}: not an argument of {_name(func)}; it takes {sorted(params)}")
        check_value(prefix + key, value, params.get(key, Any), bounds, (choices or {}).get(key))


def _name(func: Callable[..., Any]) -> str:
    owner = _owner(func)
    return owner.__name__ if owner is not None else getattr(func, "__qualname__", repr(func))


__all__ = ["ArgumentError", "BOUNDS", "Bound", "accepted", "check_arguments", "check_value", "describe", "matches"]
