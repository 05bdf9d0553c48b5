"""Hints that name a parameter, in the library's words and in the command line's.

A message tells a person what to give: ``give fs=...`` to a caller of the library,
``give --fs HZ`` at the command line. The message keeps each parameter it names as a
`Hint` (the parameter and the value suggested) inside a `Hinted` text. A `Hinted` is a
``str`` that reads as the library's keywords; the command line renders the same parts as
its flags (`Hinted.render`), so no words are ever rewritten after the fact.

>>> text = hinted("or use ", Hint("model", "sphere"), "; give ", Hint("fs"))
>>> text
"or use model='sphere'; give fs=..."
>>> text.render(lambda h: f"--{h.name}")
'or use --model; give --fs'

Texts join with ``+`` (on either side of a plain ``str``) and keep their hints; an f-string
or ``str()`` makes plain words of them, so a message that names a parameter is built with
`hinted` or ``+``. With ``ACCELCAL_STRICT_HINTS=1`` in the environment (the test suite
sets it) a `Hinted` with hints put into an f-string raises, so that no message loses its
hints unseen.

>>> ("a.csv: " + text).hints
(Hint(name='model', value='sphere'), Hint(name='fs', value=Ellipsis))
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Hint", "Hinted", "hinted", "joined", "message_of", "parts_of",
           "renamed", "squeezed"]


@dataclass(frozen=True)
class Hint:
    """A parameter a person can give: its keyword `name` in the library's calls, the
    `value` suggested (``...`` for one of theirs, ``True`` to switch it on) and, for a
    number, how it is `shown` (default ``:g``).

    >>> [Hint(*a).keyword() for a in (("fs",), ("model", "gain"), ("temperature", True),
    ...                               ("window", 0.25), ("start", 48.0, "48.00"))]
    ['fs=...', "model='gain'", 'temperature=True', 'window=0.25', 'start=48.00']
    """

    name: str
    value: Any = ...
    shown: str | None = field(default=None, repr=False)

    @property
    def text(self) -> str | None:
        """The value as written (None for ``...`` and ``True``), unquoted."""
        v = self.value
        if v is ... or v is True:
            return None
        if self.shown is not None:
            return self.shown
        return f"{v:g}" if isinstance(v, float) else str(v)

    def keyword(self) -> str:
        """The hint as a keyword argument of the library's calls."""
        v = self.value
        if self.shown is not None:
            return f"{self.name}={self.shown}"
        if v is ...:
            return f"{self.name}=..."
        if isinstance(v, float):
            return f"{self.name}={v:g}"
        return f"{self.name}={v!r}"


Part = str | Hint


class Hinted(str):
    """A text whose parts are words and `Hint` records: as a ``str``, the library's words.

    Parameters
    ----------
    parts : sequence of str or Hint
    """

    parts: tuple[Part, ...]

    def __new__(cls, parts: tuple[Part, ...] | list[Part] = ()) -> Hinted:
        flat = _flat(parts)
        obj = super().__new__(cls, "".join(p if isinstance(p, str) else p.keyword()
                                           for p in flat))
        obj.parts = flat
        return obj

    @property
    def hints(self) -> tuple[Hint, ...]:
        """The parameters the text names, in order."""
        return tuple(p for p in self.parts if isinstance(p, Hint))

    def render(self, word: Callable[[Hint], str]) -> str:
        """The text with each hint as `word` writes it (a flag, say)."""
        return "".join(p if isinstance(p, str) else word(p) for p in self.parts)

    def __add__(self, other: object) -> Hinted:
        if not isinstance(other, str):
            return NotImplemented
        return Hinted(self.parts + parts_of(other))

    def __radd__(self, other: object) -> Hinted:
        if not isinstance(other, str):
            return NotImplemented
        return Hinted(parts_of(other) + self.parts)

    def __reduce__(self) -> tuple[Any, ...]:  # crosses to and from batch workers whole
        return (Hinted, (self.parts,))

    def __format__(self, spec: str) -> str:
        if self.hints and os.environ.get("ACCELCAL_STRICT_HINTS") == "1":
            raise TypeError(f"a text with hints ({self[:60]!r}...) was put into an f-string, "
                            "which drops them: join it with + or hinted()")
        return super().__format__(spec)



def _flat(parts: tuple[Part, ...] | list[Part]) -> tuple[Part, ...]:
    out: list[Part] = []
    for p in parts:
        for q in parts_of(p) if isinstance(p, str) else (p,):
            if isinstance(q, str) and out and isinstance(out[-1], str):
                out[-1] = out[-1] + q  # plain words run together
            elif not (isinstance(q, str) and not q):
                out.append(str(q) if isinstance(q, str) else q)
    return tuple(out)


def parts_of(text: str) -> tuple[Part, ...]:
    """The parts of `text`: its own where it is `Hinted`, else the text as one part."""
    return text.parts if isinstance(text, Hinted) else (str(text),)


def hinted(*parts: Part) -> Hinted:
    """A text of words and hints (`Hinted`).

    >>> hinted("give ", Hint("fs"), " or ", Hint("points", True)).hints[1].name
    'points'
    """
    return Hinted(parts)


def joined(sep: str, items: Iterable[Part]) -> Hinted:
    """`items` (words or hints) with `sep` between them, as ``sep.join`` does for words.

    >>> joined(" or ", [Hint("model", "gain"), Hint("model", "sphere")])
    "model='gain' or model='sphere'"
    """
    parts: list[Part] = []
    for i, item in enumerate(items):
        parts.extend((sep, item) if i else (item,))
    return Hinted(parts)


def renamed(text: str, names: dict[str, str]) -> str:
    """`text` with the parameters of its hints renamed by `names` (the others kept).

    >>> renamed(hinted("choose one with ", Hint("topic", "/mag")), {"topic": "mag_topic"})
    "choose one with mag_topic='/mag'"
    """
    if not isinstance(text, Hinted):
        return text
    return Hinted([Hint(names.get(p.name, p.name), p.value, p.shown) if isinstance(p, Hint)
                   else p for p in text.parts])


def squeezed(text: str) -> str:
    """`text` with each run of white space as one space, and none at its ends (as
    ``" ".join(text.split())``), its hints kept.

    >>> squeezed(hinted("  give   ", Hint("fs"), "  now ")).parts
    ('give ', Hint(name='fs', value=Ellipsis), ' now')
    """
    if not isinstance(text, Hinted):
        return " ".join(str(text).split())
    parts = [re.sub(r"\s+", " ", p) if isinstance(p, str) else p for p in text.parts]
    if parts and isinstance(parts[0], str):
        parts[0] = parts[0].lstrip()
    if parts and isinstance(parts[-1], str):
        parts[-1] = parts[-1].rstrip()
    return Hinted(parts)


def message_of(exc: BaseException) -> str:
    """The text an exception was raised with, its hints kept (``str(exc)`` drops them)."""
    if len(exc.args) == 1 and isinstance(exc.args[0], Hinted):
        return exc.args[0]
    return str(exc)
