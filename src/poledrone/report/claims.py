"""Claims as data: what is asserted, what was measured, and the verdict computed from the two.

A :class:`Claim` holds a scenario, the thesis's words, the metric tested, the measured value,
a threshold and a comparison; its verdict is ``comparison(measured, threshold)`` and nothing
else.  :func:`render_claims` is the one function that turns claims into the report's table.
Explanations beside a verdict are either computed numbers or text chosen by a computed
condition (:func:`when`), so the report never prints a sentence that the data did not select.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Union

Threshold = Union[float, tuple[float, float]]

#: comparison name -> (test(measured, threshold), how the threshold is printed)
COMPARISONS: dict[str, tuple[Callable[[float, Threshold], bool], Callable[[Threshold, str], str]]] = {
    "<": (lambda m, t: m < t, lambda t, u: f"< {fmt(t)}{u}"),
    "<=": (lambda m, t: m <= t, lambda t, u: f"<= {fmt(t)}{u}"),
    ">": (lambda m, t: m > t, lambda t, u: f"> {fmt(t)}{u}"),
    ">=": (lambda m, t: m >= t, lambda t, u: f">= {fmt(t)}{u}"),
    "in": (lambda m, t: t[0] <= m <= t[1], lambda t, u: f"in [{fmt(t[0])}, {fmt(t[1])}]{u}"),
    "outside": (lambda m, t: not t[0] <= m <= t[1], lambda t, u: f"outside [{fmt(t[0])}, {fmt(t[1])}]{u}"),
}
HOLDS, FAILS, NO_DATA, PENDING = "holds", "fails", "no data", "pending"


def fmt(value: float | None, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; ``n/a`` for None and NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:.{digits}g}"


def when(condition: bool, text: str, otherwise: str = "") -> str:
    """``text`` if the computed ``condition`` holds, else ``otherwise``."""
    return text if condition else otherwise


@dataclass(frozen=True)
class Claim:
    """One tested statement.

    Attributes
    ----------
    scenario : the experiment, e.g. ``"set-point (1, 1, 1)"``
    thesis_text : what the thesis says (or why the row is there when the thesis says nothing)
    metric : name of the measured quantity, e.g. ``"max_abs_roll_deg"``
    measured : the measured value; None when it could not be measured (see ``pending``)
    threshold : a number, or (low, high) for ``in`` / ``outside``
    comparison : a key of :data:`COMPARISONS`
    unit : printed after numbers (``" m"``, ``" deg"``, ``" %"``)
    evidence : further measured numbers (computed by the caller)
    note : an explanation chosen by computed conditions (see :func:`when`)
    pending : why there is no measurement yet (e.g. a config key this version lacks)
    """

    scenario: str
    thesis_text: str
    metric: str
    measured: float | None
    threshold: Threshold
    comparison: str
    unit: str = ""
    evidence: str = ""
    note: str = ""
    pending: str = ""

    def __post_init__(self) -> None:
        if self.comparison not in COMPARISONS:
            raise ValueError(f"unknown comparison {self.comparison!r} (one of {', '.join(COMPARISONS)})")
        interval = self.comparison in ("in", "outside")
        if interval != isinstance(self.threshold, tuple):
            raise ValueError(f"comparison {self.comparison!r} needs {'a (low, high) pair' if interval else 'a number'}")

    @property
    def holds(self) -> bool | None:
        """``comparison(measured, threshold)``; None without a finite measurement."""
        if self.measured is None or not math.isfinite(self.measured):
            return None
        return bool(COMPARISONS[self.comparison][0](self.measured, self.threshold))

    @property
    def verdict(self) -> str:
        holds = self.holds
        if holds is None:
            return PENDING if self.pending else NO_DATA
        return HOLDS if holds else FAILS

    @property
    def test_text(self) -> str:
        """``metric comparison threshold``, e.g. ``max_abs_roll_deg < 11 deg``."""
        return f"`{self.metric}` {COMPARISONS[self.comparison][1](self.threshold, self.unit)}"


def render_claims(claims: list[Claim] | tuple[Claim, ...]) -> list[str]:
    """The markdown table of claims: one row each, the verdict computed from the row's data."""
    lines = ["| scenario | thesis | tested | measured | verdict | evidence |", "|---|---|---|---|---|---|"]
    for c in claims:
        measured = fmt(c.measured, 4) + c.unit if c.holds is not None else ("—" if c.pending else "n/a")
        verdict = f"**{c.verdict}**" + (f" ({c.pending})" if c.verdict == PENDING else "")
        comment = " ".join(part for part in (c.evidence, c.note) if part)
        cells = (c.scenario, c.thesis_text, c.test_text, measured, verdict, comment)
        lines.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")
    return lines


def count_verdicts(claims) -> dict[str, int]:
    """How many claims hold, fail, are pending or have no data."""
    out = {HOLDS: 0, FAILS: 0, PENDING: 0, NO_DATA: 0}
    for c in claims:
        out[c.verdict] += 1
    return out
