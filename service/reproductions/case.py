"""The typed case of the validation suite (issue 20 item 1): one reproduction of a seed's number.

A :class:`Case` names what it reproduces (``source``: the seed and its table, figure or equation),
the quantity and its unit, where the reference comes from (``origin``: printed in the seed, a
closed form, an independent model) and the tolerance; ``compute(plot)`` returns an
:class:`Outcome` (the computed value, the reference, the secondary checks, a PNG when asked).
:func:`run_case` turns both into a :class:`CaseResult`. ``stiffplan validate`` and the pytest
suite (tests/test_reproductions.py) run the same cases: no number of a seed lives twice.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

Origin = Literal["printed in the seed", "closed form", "independent model"]
Kind = Literal["rel", "abs", "at_most", "at_least"]


@dataclass(frozen=True)
class Tolerance:
    """How far the value may be from the reference.

    ``rel``: |value - reference| <= amount |reference|; ``abs``: |value - reference| <= amount
    [unit]; ``at_most`` / ``at_least``: the reference is a bound, value <= reference + margin or
    value >= reference - margin, the margin ``amount`` [unit] (or ``amount`` |reference| when
    ``relative``)."""

    kind: Kind
    amount: float
    unit: str = ""
    relative: bool = False

    def margin(self, reference: float) -> float:
        rel = self.kind == "rel" or self.relative
        return self.amount * abs(reference) if rel else self.amount

    def admits(self, value: float, reference: float) -> bool:
        if not (math.isfinite(value) and math.isfinite(reference)):
            return False
        m = self.margin(reference)
        if self.kind in ("rel", "abs"):
            return abs(value - reference) <= m
        if self.kind == "at_most":
            return value <= reference + m
        return value >= reference - m

    def text(self) -> str:
        """The tolerance as a reviewer reads it, with its unit."""
        u = f" {self.unit}" if self.unit else ""
        if self.kind == "rel":
            return f"within {self.amount:.3g} relative"
        if self.kind == "abs":
            return f"within +/- {self.amount:.3g}{u}"
        op = "<=" if self.kind == "at_most" else ">="
        sign = "+" if self.kind == "at_most" else "-"
        if self.amount == 0:
            return f"{op} reference"
        amount = f"{self.amount:.3g} x |reference|" if self.relative else f"{self.amount:.3g}{u}"
        return f"{op} reference {sign} {amount}"


@dataclass(frozen=True)
class Detail:
    """A secondary check of a case (a further entry of a table, a claim of the seed's text):
    ``passed`` None for a number shown for information only."""

    item: str
    reference: str
    value: str
    passed: bool | None = None


@dataclass(frozen=True)
class Outcome:
    """What a case computed: the headline value and its reference [the case's unit], the
    secondary checks, a PNG plot (when asked and the seed has a figure) and a note."""

    value: float
    reference: float
    details: tuple[Detail, ...] = ()
    plot: bytes | None = None
    note: str = ""


@dataclass(frozen=True)
class Case:
    """One reproduction. ``figure`` is the seed's figure the plot stands beside (None: no plot);
    ``slow`` cases (closed-loop simulations, a full plan) are left out of the quick pytest set."""

    name: str
    source: str
    quantity: str
    unit: str
    origin: Origin
    reference_note: str
    tolerance: Tolerance
    compute: Callable[[bool], Outcome]
    figure: str | None = None
    slow: bool = False


@dataclass(frozen=True)
class CaseResult:
    """A case run: its definition, the outcome, pass/fail and the wall time [s]. ``error`` is the
    message of an exception the computation raised (the case then fails)."""

    case: Case
    outcome: Outcome | None
    passed: bool
    seconds: float
    error: str | None = None

    @property
    def value(self) -> float:
        return self.outcome.value if self.outcome else math.nan

    @property
    def reference(self) -> float:
        return self.outcome.reference if self.outcome else math.nan

    def summary(self) -> str:
        """One line: name, value against reference and tolerance, verdict, failing details."""
        c = self.case
        if self.error is not None:
            return f"{c.name}: FAILED ({self.error})"
        bad = [d for d in self.outcome.details if d.passed is False] if self.outcome else []
        more = "; ".join(f"{d.item}: {d.value} vs {d.reference}" for d in bad)
        return (f"{c.name}: {'passed' if self.passed else 'FAILED'}: {c.quantity} = {self.value:.6g} {c.unit} "
                f"against {self.reference:.6g} ({c.tolerance.text()})" + (f"; failing: {more}" if more else ""))


def run_case(case: Case, plot: bool = False) -> CaseResult:
    """Compute a case; it passes when the value is within the tolerance of the reference and
    no secondary check failed. An ordinary exception fails the case with its message (an
    interrupt propagates)."""
    t0 = time.perf_counter()
    try:
        out = case.compute(plot)
    except Exception as e:  # noqa: BLE001 - a case that cannot be computed fails in the report
        return CaseResult(case, None, False, time.perf_counter() - t0, f"{type(e).__name__}: {e}")
    ok = case.tolerance.admits(out.value, out.reference) and all(d.passed is not False for d in out.details)
    return CaseResult(case, out, bool(ok), time.perf_counter() - t0)
