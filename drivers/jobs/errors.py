"""What to do when printing a tile fails: retry now, retry later, hold for the operator, or stop.

The four outcomes follow CUPS's backend codes (``RETRY_CURRENT``, ``RETRY``, ``HOLD``, ``STOP``;
``shared/specs/profiles-and-jobs.md`` section 4). :func:`classify` maps any exception raised
while preparing, sending or waiting for one tile to a :class:`Disposition` with the operator's
message and advice, by the first matching row of :data:`RULES`:

=====================  ===================================  ============  ======================
rule                   exception                            action        why
=====================  ===================================  ============  ======================
``nak-storm``          ProtocolError "refused (NAK)"        RETRY_NOW     a fresh link may clear
                                                                          it; then HOLD
``short-write``        ShortWrite                           RETRY_NOW     then HOLD
``busy``               DeviceBusy                           RETRY_LATER   usblp/CUPS may let go;
                                                                          then HOLD
``ribbon-out``         PrinterFault (ribbon)                HOLD          replace the cassette
``media-missing``      PrinterFault (paper/film/tile)       HOLD          load the film or tile
``cover-open``         PrinterFault (cover)                 HOLD          close the cover
``jam``                PrinterFault (jam/misfeed)           HOLD          clear the jam
``job-rejected``       PrinterFault (rejected)              STOP          the job bytes are bad
``printer-fault``      any other PrinterFault               HOLD          look at the printer
``rip-rejected``       PrinterFault (rip-rejected)          HOLD          read the RIP's report
``rip-no-answer``      TransportTimeout from a hot folder   HOLD          is the RIP running?
``no-answer``          TransportTimeout                     HOLD          power-cycle (misfeed)
``disconnected``       Disconnected                         HOLD          plug the cable back
``permission``         PermissionDenied                     STOP          fix access (udev rule)
``not-found``          DeviceNotFound                       STOP          wrong URI / no printer
``missing-package``    MissingDependency                    STOP          install pyusb/pyserial
``protocol``           ProtocolError (other)                STOP          wrong model or link
``transport``          any other TransportError             STOP
``os-error``           OSError                              STOP          disk, permissions
``bad-input``          ValueError                           STOP          stack/profile/URI
``unexpected``         anything else                        STOP          a bug: report it
=====================  ===================================  ============  ======================

A PrinterFault's condition comes from its ``.condition`` attribute when a driver sets one
(issue 6's drivers can), else from keywords in its message (:data:`FAULT_CONDITIONS`).

**Budgets and deadlines.** :class:`RetryPolicy` bounds the retries of one tile in one run: after
``immediate_retries`` RETRY_NOW (default 2) or ``later_retries`` RETRY_LATER (default 3, each
after ``later_wait_s``), the disposition becomes HOLD, so nothing retries forever; every wait is
bounded by ``later_wait_s`` and the whole retrying of a tile by ``max_retry_s``. HOLD and STOP
are not retried in the run: the tile is journalled ``held`` (the operator fixes the printer and
resumes: nothing is lost) or ``failed`` (resume retries it once the cause is fixed).

Public objects: :class:`Disposition`, :class:`RetryPolicy`, :func:`classify`, :data:`RULES`,
:data:`RETRY_NOW`, :data:`RETRY_LATER`, :data:`HOLD`, :data:`STOP`, :data:`ACTIONS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from drivers.transports.errors import (DeviceBusy, DeviceNotFound, Disconnected,
                                       MissingDependency, PermissionDenied, PrinterFault,
                                       ProtocolError, ShortWrite, TransportError,
                                       TransportTimeout)

__all__ = ["Disposition", "RetryPolicy", "classify", "RULES", "FAULT_CONDITIONS", "RETRY_NOW",
           "RETRY_LATER", "HOLD", "STOP", "ACTIONS"]

RETRY_NOW, RETRY_LATER, HOLD, STOP = "retry-now", "retry-later", "hold", "stop"
ACTIONS = (RETRY_NOW, RETRY_LATER, HOLD, STOP)


@dataclass(frozen=True)
class Disposition:
    """What the runner does about one error.

    Attributes
    ----------
    action : str
        One of :data:`ACTIONS`.
    message : str
        What went wrong (device and cause), one line.
    advice : str
        What the operator should do (for HOLD/STOP), or what happens next (retries).
    rule : str
        The :data:`RULES` row that matched (``"ribbon-out"``...), for logs and tests.
    wait_s : float
        Seconds to wait before a RETRY_LATER (0 otherwise).
    """

    action: str
    message: str
    advice: str
    rule: str = ""
    wait_s: float = 0.0

    @property
    def text(self) -> str:
        """``message`` and ``what to do: advice`` on two lines (the journal's note)."""
        return self.message + (f"\n  what to do: {self.advice}" if self.advice else "")


@dataclass(frozen=True)
class RetryPolicy:
    """Retry budgets of one tile within one run (see the module docstring)."""

    immediate_retries: int = 2
    later_retries: int = 3
    later_wait_s: float = 30.0       # CUPS's JobRetryInterval default
    max_retry_s: float = 300.0       # no tile retries for longer than this in one run


#: PrinterFault condition -> keywords of its message (lower case), checked in order.
FAULT_CONDITIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("job-rejected", ("rejected", "did not decode", "malformed")),
    ("ribbon-out", ("ribbon", "cassette")),
    ("cover-open", ("cover",)),
    ("jam", ("jam", "misfeed")),
    ("media-missing", ("paper", "film", "media", "tile missing", "no tile", "sheet missing")),
)

_FAULT_ADVICE = {
    "ribbon-out": "replace the empty or missing ribbon cassette; the partly printed film is "
                  "waste (the sheet restarts from the beginning)",
    "media-missing": "load the film sheet (or put the tile in place) as the load instructions "
                     "say",
    "cover-open": "close the printer's cover",
    "jam": "open the printer, remove the jammed film, close it",
    "printer-fault": "look at the printer's panel and fix what it reports",
}


def _fault_condition(exc: BaseException) -> str:
    given = getattr(exc, "condition", None)
    if isinstance(given, str) and given:
        return given
    text = getattr(exc, "message", str(exc)).lower()
    for condition, words in FAULT_CONDITIONS:
        if any(w in text for w in words):
            return condition
    return "printer-fault"


def _is_nak_storm(exc: BaseException) -> bool:
    return isinstance(exc, ProtocolError) and "refused (nak)" in exc.message.lower()


def _fault(condition: str) -> Callable[[BaseException], bool]:
    return lambda e: isinstance(e, PrinterFault) and _fault_condition(e) == condition


def _is(*classes: type) -> Callable[[BaseException], bool]:
    return lambda e: isinstance(e, classes)


def _is_hotfolder_timeout(exc: BaseException) -> bool:
    return isinstance(exc, TransportTimeout) and exc.device.startswith(("hotfolder://",
                                                                         "sim://rip"))


_RESUME = "then resume the job"
#: (rule, matches, action, advice or None to use the exception's own ``.advice``), first match wins.
RULES: tuple[tuple[str, Callable[[BaseException], bool], str, str | None], ...] = (
    ("nak-storm", _is_nak_storm, RETRY_NOW, None),
    ("short-write", _is(ShortWrite), RETRY_NOW, None),
    ("busy", _is(DeviceBusy), RETRY_LATER, None),
    ("job-rejected", _fault("job-rejected"), STOP, None),
    ("rip-rejected", _fault("rip-rejected"), HOLD, None),
    ("ribbon-out", _fault("ribbon-out"), HOLD, None),
    ("media-missing", _fault("media-missing"), HOLD, None),
    ("cover-open", _fault("cover-open"), HOLD, None),
    ("jam", _fault("jam"), HOLD, None),
    ("printer-fault", _is(PrinterFault), HOLD, None),
    ("rip-no-answer", _is_hotfolder_timeout, HOLD, None),
    ("no-answer", _is(TransportTimeout), HOLD,
     "the printer stopped answering (after a misfeed the MD-5500 stays silent until it is "
     "power-cycled): check for a misfed or jammed film, switch the printer off and on; the "
     "partly printed film is waste"),
    ("disconnected", _is(Disconnected), HOLD,
     "plug the printer's cable back in and check its power; the partly sent film is waste "
     "(an ALPS sheet cannot continue mid-sheet)"),
    ("permission", _is(PermissionDenied), STOP, None),
    ("not-found", _is(DeviceNotFound), STOP, None),
    ("missing-package", _is(MissingDependency), STOP, None),
    ("protocol", _is(ProtocolError), STOP, None),
    ("transport", _is(TransportError), STOP, None),
    ("os-error", _is(OSError), STOP, "check the disk (space, permissions) and the job folder"),
    ("bad-input", _is(ValueError), STOP, "check the stack, the profiles and the device URI"),
    ("unexpected", _is(Exception), STOP,
     "this is a bug in multilayer: report it with the job folder; the journal says which "
     "tile it stopped at"),
)


def _message(exc: BaseException) -> str:
    if isinstance(exc, TransportError):
        return f"{exc.device}: {exc.message}"
    text = str(exc) or type(exc).__name__
    return text if isinstance(exc, (OSError, ValueError)) else f"{type(exc).__name__}: {text}"


def classify(exc: BaseException, attempt: int = 0, policy: RetryPolicy | None = None,
             retry_s: float = 0.0) -> Disposition:
    """The disposition of an error raised while printing one tile.

    Parameters
    ----------
    exc : BaseException
        The error (KeyboardInterrupt is the runner's business, not classified here).
    attempt : int
        Retries of this kind already made for this tile in this run.
    policy : RetryPolicy, optional
        The budgets (default :class:`RetryPolicy()`).
    retry_s : float
        Seconds already spent retrying this tile; past ``policy.max_retry_s`` retries hold.

    Returns
    -------
    Disposition
        A retry beyond its budget comes back as HOLD (rule ``"<rule>-exhausted"``) with the
        error's own advice.
    """
    policy = policy or RetryPolicy()
    for rule, matches, action, advice in RULES:
        if matches(exc):
            break
    else:                                   # not an Exception (e.g. SystemExit)
        rule, _, action, advice = RULES[-1]
    own = getattr(exc, "advice", "") or ""
    if rule in _FAULT_ADVICE and not own:
        own = _FAULT_ADVICE[rule]
    text = advice if advice is not None else own
    if action in (HOLD, STOP) and rule != "unexpected":
        text = f"{text}; {_RESUME}" if text else _RESUME
    message = _message(exc)
    budget = {RETRY_NOW: policy.immediate_retries, RETRY_LATER: policy.later_retries}.get(action)
    if budget is not None:
        if attempt < budget and retry_s < policy.max_retry_s:
            wait = policy.later_wait_s if action == RETRY_LATER else 0.0
            note = (f"retry {attempt + 1} of {budget}" + (f" in {wait:g} s" if wait else
                                                          " now, on a fresh link"))
            return Disposition(action, message, note, rule, wait)
        tries = f"still failing after {attempt} retr{'y' if attempt == 1 else 'ies'}"
        return Disposition(HOLD, f"{message} ({tries})",
                           f"{own or 'look at the printer and its connection'}; {_RESUME}",
                           f"{rule}-exhausted")
    return Disposition(action, message, text, rule)
