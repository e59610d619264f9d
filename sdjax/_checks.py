"""Shape and dtype contracts checked once, at the entry of each public kernel.

A contract is a string of space-separated dimensions, e.g. ``"h w 2"``: an integer is a
fixed size, a name binds on first use and must agree everywhere after (``depth`` and
``uv`` share ``h`` and ``w``), ``_`` is any size, and a leading ``...`` admits any number
of leading axes. Shapes are static under ``jax.jit`` and ``jax.vmap``, so these checks run
at trace time and cost nothing in the compiled step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _fmt(shape) -> str:
    return str(tuple(int(d) for d in shape))


class Contract:
    """Checks arguments of one public function against named shape patterns.

    Example::

        c = Contract("reproject")
        depth = c.floating("depth_tgt", depth_tgt, "h w")
        T = c.floating("T_src_tgt", T_src_tgt, "4 4", like=depth)
    """

    def __init__(self, fn: str):
        self.fn = fn
        self.dims: dict[str, int] = {}

    def _fail(self, name: str, what: str) -> None:
        raise ValueError(f"{self.fn}: argument `{name}` {what}")

    def shape(self, name: str, x, spec: str):
        """Converts ``x`` to an array and checks its shape against ``spec``."""
        try:
            x = jnp.asarray(x)
        except TypeError as e:
            self._fail(name, f"must be an array, got {type(x).__name__} ({e})")
        tokens = spec.split()
        need = "[" + ", ".join(tokens) + "]"
        leading = bool(tokens) and tokens[0] == "..."
        fixed = tokens[1:] if leading else tokens
        if (x.ndim < len(fixed)) if leading else (x.ndim != len(fixed)):
            self._fail(name, f"must have shape {need}, got shape {_fmt(x.shape)}")
        trailing = x.shape[x.ndim - len(fixed):]
        for token, size in zip(fixed, trailing):
            if token == "_":
                continue
            if token.isdigit():
                if size != int(token):
                    self._fail(name, f"must have shape {need}, got shape {_fmt(x.shape)}")
                continue
            bound = self.dims.setdefault(token, size)
            if bound != size:
                self._fail(
                    name,
                    f"must have shape {need} with {token}={bound} (from an earlier "
                    f"argument), got shape {_fmt(x.shape)}",
                )
        return x

    def floating(self, name: str, x, spec: str, *, like=None):
        """Checks the shape and that ``x`` is floating (and of ``like``'s dtype)."""
        x = self.shape(name, x, spec)
        if not jnp.issubdtype(x.dtype, jnp.floating):
            self._fail(name, f"must be a floating array (float32 or float64), got dtype {x.dtype}")
        if like is not None and x.dtype != like.dtype:
            self._fail(name, f"must have the same dtype as the other inputs ({like.dtype}), got {x.dtype}")
        return x

    def integer(self, name: str, x, spec: str):
        """Checks the shape and that ``x`` has an integer dtype."""
        x = self.shape(name, x, spec)
        if not jnp.issubdtype(x.dtype, jnp.integer):
            self._fail(name, f"must be an integer array (class labels), got dtype {x.dtype}")
        return x

    def positive_int(self, name: str, value, *, minimum: int = 1) -> int:
        """Checks a static Python integer argument such as an image size."""
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            self._fail(name, f"must be an integer >= {minimum}, got {value!r}")
        if value < minimum:
            self._fail(name, f"must be an integer >= {minimum}, got {value}")
        return int(value)

    def positive_float(self, name: str, value):
        """Checks a positive scalar, such as a scale factor; traced values pass unchecked."""
        try:
            v = float(value)
        except jax.errors.ConcretizationTypeError:
            return value
        except (TypeError, ValueError):
            self._fail(name, f"must be a positive number, got {value!r}")
        if not np.isfinite(v) or v <= 0:
            self._fail(name, f"must be a positive finite number, got {value!r}")
        return v
