"""Errors that name what was wrong, in the words of whoever called.

``ArgumentError`` is a ``ValueError`` about a library function's arguments. Its message
is a template with one field per argument it names, so the library reports it in its own
parameter names (``gt=/data/gt.npz: no such file``) and the command line in its flags
(``--gt /data/gt.npz: no such file``) from the same raise. ``DataError``
(``sdjax.data.errors``) is the other kind: a file on disk that is not what it should be.
"""

from __future__ import annotations

import re
from typing import Any, Mapping


class _Named:
    """One argument in a message: ``{x}`` renders name and value, ``{x:name}`` the name alone."""

    def __init__(self, name: str, value: Any, flag: str | None):
        self.name, self.value, self.flag = name, value, flag

    def __format__(self, spec: str) -> str:
        if self.flag is None:
            return f"`{self.name}`" if spec == "name" else f"{self.name}={self.value}"
        return self.flag if spec == "name" else f"{self.flag} {self.value}"


class ArgumentError(ValueError):
    """A bad argument value (or combination) of a library function.

    Args:
      template: the message, with a ``{name}`` (name and value) or ``{name:name}`` (name
        only) field for each argument it refers to.
      **arguments: the arguments' values, by parameter name.
    """

    def __init__(self, template: str, **arguments: Any):
        self.template, self.arguments = template, arguments
        super().__init__(self.render())

    def render(self, flags: Mapping[str, str] | None = None) -> str:
        """The message in parameter names, or with ``flags`` (parameter -> command-line
        flag; a parameter not in it keeps its name) in a command line's words."""
        fields = {n: _Named(n, v, None if flags is None else flags.get(n, n)) for n, v in self.arguments.items()}
        # Only the named fields are substituted: other braces (an embedded exception's
        # text, a dict) stay as they are.
        pattern = re.compile(r"\{(" + "|".join(map(re.escape, fields)) + r")(?::(name))?\}") if fields else None
        if pattern is None:
            return self.template
        return pattern.sub(lambda m: format(fields[m.group(1)], m.group(2) or ""), self.template)
