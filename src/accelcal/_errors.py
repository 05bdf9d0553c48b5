"""The exceptions and the warning class of accelcal.

Every message names what is wrong and says how to fix it; the command line prints the
message as one line and exits with the code of the class (`exit_code`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ._hints import Hinted, message_of, parts_of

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

    def __format__(self, spec: str) -> str:  # an f-string would drop the text's hints
        text = message_of(self)
        return format(text, spec) if isinstance(text, Hinted) else super().__format__(spec)


class InputError(AccelcalError, ValueError):
    """The input (a file, an array or an argument) is malformed or missing."""

    exit_code = 2


class InsufficientDataError(AccelcalError):
    """The data are valid but cannot support the request (too few or badly spread poses).

    A refusal is a record: its text and the fields it declares at construction, which a
    report, a batch row or a program reads instead of the words.

    Parameters
    ----------
    text : str
        What is wrong and how to fix it.
    reason : str, optional
        Machine-readable cause ("too_few_periods", "one_axis", "few_directions",
        "undetermined", "too_few_moves", "moves_do_not_fit" ...); None when not classified.
    periods : int, optional
        The still periods the refusal judged.
    still : StillPeriods, optional
        Those periods, when the caller has them (a report of the refusal needs no second
        pass over the recording).
    alternatives : tuple of str
        Other models these very periods support (each checked by fitting it), richest first.
    identifiability : Identifiability, optional
        The verdict on the parameters the refusal rests on (`accelcal.estimate`).
    sensor : str, optional
        The sensor refused, where it is not the accelerometer ("magnetometer").

    Examples
    --------
    >>> exc = InsufficientDataError("one pose only: add poses", reason="too_few_periods",
    ...                             periods=1)
    >>> str(exc), exc.reason, exc.periods, exc.alternatives
    ('one pose only: add poses', 'too_few_periods', 1, ())
    >>> import pickle
    >>> pickle.loads(pickle.dumps(exc)).reason  # crosses to and from batch workers whole
    'too_few_periods'
    """

    exit_code = 3
    reason: str | None
    periods: int | None
    still: Any
    alternatives: tuple[str, ...]
    identifiability: Any
    sensor: str | None

    def __init__(self, text: str = "", *, reason: str | None = None, periods: int | None = None,
                 still: Any = None, alternatives: tuple[str, ...] = (),
                 identifiability: Any = None, sensor: str | None = None) -> None:
        super().__init__(text)
        self.reason, self.periods, self.still = reason, periods, still
        self.alternatives = tuple(alternatives)
        self.identifiability, self.sensor = identifiability, sensor

    def fields(self) -> dict[str, Any]:
        """The declared fields by name (not the text)."""
        return {"reason": self.reason, "periods": self.periods, "still": self.still,
                "alternatives": self.alternatives, "identifiability": self.identifiability,
                "sensor": self.sensor}

    def __reduce__(self) -> tuple[Any, ...]:  # the fields pickle with the text
        return (_refusal, (type(self), message_of(self), self.fields()))


def _refusal(cls: type[InsufficientDataError], text: str,
             fields: dict[str, Any]) -> InsufficientDataError:
    return cls(text, **fields)


class ConvergenceError(AccelcalError):
    """An iterative solver did not reach a solution."""

    exit_code = 3


class Notice(Hinted):
    """A warning as a record: its text, a machine-readable `kind` and the `fix` (or "").

    A `str` (so a result's warnings print and serialise as text), whose attributes let a
    report or a program act on the warning without reading its words; its text and its fix
    keep the parameters they name (`accelcal._hints.Hinted`), for the command line to write
    as flags.

    >>> n = Notice("one pose only; add poses", kind="coverage", fix="add poses")
    >>> n, n.kind, n.fix
    ('one pose only; add poses', 'coverage', 'add poses')
    """

    kind: str
    fix: str

    def __new__(cls, text: str, kind: str = "other", fix: str = "") -> Notice:
        obj = super().__new__(cls, parts_of(text))
        obj.kind = kind
        obj.fix = fix
        return obj

    def __reduce__(self) -> tuple[Any, ...]:  # pickles across processes, hints and all
        return (Notice, (Hinted(self.parts), self.kind, self.fix))

    def to_dict(self) -> dict[str, str]:
        """``{"text", "kind", "fix"}``, for JSON (the texts keep their hints)."""
        return {"text": Hinted(self.parts), "kind": self.kind, "fix": self.fix}

    def worded(self, wording: Callable[[str], str]) -> Notice:
        """The same notice, its text and fix as `wording` words them (its kind kept).

        >>> Notice("or use x=1", kind="k", fix="use x=1").worded(str.upper).fix
        'USE X=1'
        """
        return Notice(wording(Hinted(self.parts)), self.kind, wording(self.fix))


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
