"""Named choices for the nonlinear term f(x(k), x(k−τ(k))) of eq. (1).

``plant.f`` takes one of the names in :data:`NONLINEARITIES` or a dotted path
``package.module:function`` to a user function with the same signature.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import torch

from dhp_torch.config import ConfigError
from dhp_torch.core.constants import DTYPE

Nonlinearity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def zero(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """f = 0: the plant of eq. (1) is linear with time-varying uncertainty (Example 1's default)."""
    return torch.zeros_like(x)


def example2(x: torch.Tensor, x_del: torch.Tensor) -> torch.Tensor:
    """Example 2: f = [x2(k−τ)·x3(k−τ), 0, x1(k−τ)·sin(x2(k−τ))]ᵀ, ``(batch, 3)``."""
    x1, x2, x3 = x_del.unbind(-1)
    return torch.stack((x2 * x3, torch.zeros_like(x1), x1 * torch.sin(x2)), dim=-1)


NONLINEARITIES: dict[str, Nonlinearity] = {"zero": zero, "example2": example2}


def callable_spec(fn: Callable) -> str:
    """``module:qualname`` of a function, the form ``plant.f`` takes; what a saved run records."""
    return f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', type(fn).__name__)}"


def resolve(spec: str | Nonlinearity | None, n: int | None = None) -> Nonlinearity:
    """The function named by ``plant.f`` (or a callable itself); with ``n``, checked by :func:`check`."""
    fn = spec if callable(spec) else _lookup(spec)
    if n is not None:
        check(fn, getattr(spec, "__qualname__", None) or spec or "zero", n)
    return fn


def check(fn: Nonlinearity, spec: str, n: int) -> None:
    """Call ``fn`` on zeros ``(2, n), (2, n)``: it must return a finite tensor ``(2, n)``.

    A function of the wrong signature (``plant.f=os:getcwd``) or for another n fails here, when the
    plant is built, instead of at the first simulated step.
    """
    expected = f"{spec!r} must map x, x_del of shape (batch, n={n}) to a finite (batch, {n}) tensor"
    zeros = torch.zeros(2, n, dtype=DTYPE)
    try:
        with torch.no_grad():
            out = fn(zeros.clone(), zeros.clone())
    except Exception as exc:
        reason = " ".join(f"{type(exc).__name__}: {exc}".split())
        raise ConfigError("plant.f", f"{expected}; on zeros (2, {n}) it raised {reason}") from None
    if not isinstance(out, torch.Tensor):
        raise ConfigError("plant.f", f"{expected}; on zeros (2, {n}) it returned a {type(out).__name__}")
    if tuple(out.shape) != (2, n):
        raise ConfigError("plant.f", f"{expected}; on zeros (2, {n}) it returned shape {tuple(out.shape)}")
    if not bool(torch.isfinite(out).all()):
        raise ConfigError("plant.f", f"{expected}; on zeros (2, {n}) it returned non-finite values")


def _lookup(spec: str | None) -> Nonlinearity:
    if spec is None or (isinstance(spec, str) and spec in NONLINEARITIES):
        return NONLINEARITIES[spec or "zero"]
    if isinstance(spec, str) and ":" in spec:
        module, _, attr = spec.partition(":")
        try:
            fn = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError("plant.f", f"cannot import {spec!r}: {exc}") from exc
        if not callable(fn):
            raise ConfigError("plant.f", f"{spec!r} is not callable")
        return fn
    allowed = ", ".join(NONLINEARITIES) + ", or 'package.module:function'"
    raise ConfigError("plant.f", f"unknown option {spec!r}; allowed: {allowed}")
