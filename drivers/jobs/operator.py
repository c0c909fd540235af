"""The person at the printer, as the print runner sees them: asked, told, shown progress.

The runner (:mod:`drivers.jobs.runner`) never touches a terminal itself; it talks to an
:class:`Operator`, so tests drive it with a scripted one. :class:`TerminalOperator` asks on the
terminal (answers from stdin, everything else on stderr, so ``--json`` output on stdout stays
clean); :class:`AutoOperator` is ``--yes``: it confirms everything, decides nothing it was not told
(``interactive`` is False, so the runner asks the command-line flags instead).

Public objects: :class:`Operator`, :class:`TerminalOperator`, :class:`AutoOperator`,
:func:`progress_bar`, :func:`format_duration`.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Protocol, TextIO, runtime_checkable

__all__ = ["Operator", "TerminalOperator", "AutoOperator", "progress_bar", "format_duration"]


def format_duration(seconds: float) -> str:
    """A duration for the operator: ``"45 s"`` below 2 min, else ``"3.5 min"``, never ``0 min``.

    Parameters
    ----------
    seconds : float
        The duration, s (>= 0).
    """
    s = max(float(seconds), 0.0)
    if s < 120:
        return f"{s:.0f} s" if s >= 9.5 else f"{s:.2g} s"
    return f"{s / 60:.1f} min"


def progress_bar(fraction: float, width: int = 24) -> str:
    """``"[#########               ]"``: ``fraction`` (clipped to 0..1) of ``width`` cells."""
    f = min(max(float(fraction), 0.0), 1.0)
    return f"[{'#' * int(width * f):<{width}}]"


@runtime_checkable
class Operator(Protocol):
    """What the runner needs from the operator.

    ``interactive``: True when ``choose`` can really ask (a terminal), False for automation.
    ``progress(label, fraction, detail)`` draws a progress line (``fraction`` in 0..1; 1 ends it).
    """

    interactive: bool

    def confirm(self, prompt: str) -> bool: ...

    def choose(self, prompt: str, options: Sequence[str]) -> str: ...

    def say(self, text: str) -> None: ...

    def progress(self, label: str, fraction: float, detail: str = "") -> None: ...


class _Stream:
    def __init__(self, stream: TextIO | None = None, *, bars: bool = True, quiet: bool = False):
        self.stream = stream
        self.bars = bars
        self.quiet = quiet
        self._open_line = False

    @property
    def _out(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def _end_line(self) -> None:
        if self._open_line:
            self._out.write("\n")
            self._open_line = False

    def say(self, text: str) -> None:
        if self.quiet:
            return
        self._end_line()
        self._out.write(text.rstrip("\n") + "\n")
        self._out.flush()

    def progress(self, label: str, fraction: float, detail: str = "") -> None:
        if self.quiet or not self.bars:
            return
        self._out.write(f"\r  {label:>8} {progress_bar(fraction)} {detail:<44}")
        self._open_line = True
        if fraction >= 1.0:
            self._end_line()
        self._out.flush()


class TerminalOperator(_Stream):
    """Asks on the terminal: prompts and output on ``stream`` (stderr), answers from ``input``.

    End of input (Ctrl-D) or Ctrl-C at a prompt raises KeyboardInterrupt: the runner stops
    cleanly and says where the job is.
    """

    interactive = True

    def __init__(self, stream: TextIO | None = None, input: TextIO | None = None):
        super().__init__(stream)
        self.input = input

    def _ask(self, prompt: str) -> str:
        self._end_line()
        self._out.write(prompt)
        self._out.flush()
        line = (self.input or sys.stdin).readline()
        if not line:
            self._out.write("\n")
            raise KeyboardInterrupt("end of input")
        return line.strip().lower()

    def confirm(self, prompt: str) -> bool:
        question = f"{prompt.rstrip()} [Y/n] "
        while True:
            answer = self._ask(question)
            if answer in ("", "y", "yes"):
                return True
            if answer in ("n", "no", "q", "quit"):
                return False
            question = "  please answer y or n: "

    def choose(self, prompt: str, options: Sequence[str]) -> str:
        question = f"{prompt.rstrip()} [{'/'.join(options)}] "
        while True:
            answer = self._ask(question)
            hits = [o for o in options if o == answer] or [o for o in options
                                                           if answer and o.startswith(answer)]
            if len(hits) == 1:
                return hits[0]
            question = f"  please answer one of {', '.join(options)}: "


class AutoOperator(_Stream):
    """``--yes``: confirms every prompt (when ``yes``), never chooses (``choose`` returns "").

    With ``yes=False`` (no terminal and no ``--yes``) it confirms nothing, so the runner stops
    where a person would have been asked. Prompts are echoed with the answer given.
    """

    interactive = False

    def __init__(self, stream: TextIO | None = None, *, yes: bool = True, quiet: bool = False,
                 bars: bool = False):
        super().__init__(stream, bars=bars, quiet=quiet)
        self.yes = yes

    def confirm(self, prompt: str) -> bool:
        self.say(f"{prompt.rstrip()} -> {'yes (--yes)' if self.yes else 'no (not a terminal; pass --yes)'}")
        return self.yes

    def choose(self, prompt: str, options: Sequence[str]) -> str:
        return ""
