"""The exceptions and the warning class of accelcal.

Every message names what is wrong and says how to fix it; the command line prints the
message as one line and exits with the code of the class (`exit_code`).
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = [
    "AccelcalError",
    "AccelcalWarning",
    "ConvergenceError",
    "InputError",
    "InsufficientDataError",
    "Notice",
]


class AccelcalError(Exception):
    """Base class of every error accelcal raises on purpose."""

    exit_code: int = 2


class InputError(AccelcalError, ValueError):
    """The input (a file, an array or an argument) is malformed or missing."""

    exit_code = 2


class InsufficientDataError(AccelcalError):
    """The data are valid but cannot support the request (too few or badly spread poses)."""

    exit_code = 3


class ConvergenceError(AccelcalError):
    """An iterative solver did not reach a solution."""

    exit_code = 3


class Notice(str):
    """A warning as a record: its text, a machine-readable `kind` and the `fix` (or "").

    A `str` (so a result's warnings print and serialise as text), whose attributes let a
    report or a program act on the warning without reading its words.

    >>> n = Notice("one pose only; add poses", kind="coverage", fix="add poses")
    >>> n, n.kind, n.fix
    ('one pose only; add poses', 'coverage', 'add poses')
    """

    kind: str
    fix: str

    def __new__(cls, text: str, kind: str = "other", fix: str = "") -> Notice:
        obj = super().__new__(cls, text)
        obj.kind = kind
        obj.fix = fix
        return obj

    def __reduce__(self) -> tuple[type, tuple[str, str, str]]:  # pickles across processes
        return (Notice, (str(self), self.kind, self.fix))

    def to_dict(self) -> dict[str, str]:
        """``{"text", "kind", "fix"}``, for JSON."""
        return {"text": str(self), "kind": self.kind, "fix": self.fix}

    def worded(self, wording: Callable[[str], str]) -> Notice:
        """The same notice, its text and fix as `wording` words them (its kind kept).

        >>> Notice("or use x=1", kind="k", fix="use x=1").worded(str.upper).fix
        'USE X=1'
        """
        return Notice(wording(str(self)), self.kind, wording(self.fix))


class AccelcalWarning(UserWarning):
    """A result was produced, but something about it deserves attention.

    `kind` and `fix` come from the `Notice` it is raised with ("other" and "" otherwise).
    """

    @property
    def kind(self) -> str:
        return getattr(self.args[0], "kind", "other") if self.args else "other"

    @property
    def fix(self) -> str:
        return getattr(self.args[0], "fix", "") if self.args else ""
