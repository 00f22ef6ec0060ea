"""The validation suite (issue 20 item 1): every reproduction of a seed's number as one typed
:class:`~service.reproductions.case.Case`, one module per source:

- ``thesis_stiffness``: thesis Tables 2-6, Eq. 36, Fig. 18;
- ``thesis_planning``: the planner against the thesis's DE, Figs 22-24;
- ``hydraulics``: the hydraulic components' closed forms and seed 000 / seed 001 ratings;
- ``seed001``: seed 001's Stewart platform (Table 2) and its simulated cases (Figs 10-13);
- ``identification``: the thesis's chapter 4 identification (sec. 4.3.3 A and B), source "identification";
- ``seed000``: seed 000's CMM/SCEE (built-in robot ``cmm``): gain rules, modes, static forces,
  decoupling, acceleration feedback, steps (cases ``cmm-*``).

``stiffplan validate`` (service.cli_validate) and tests/test_reproductions.py run the same cases.
The registry lives in service/ because it reaches every lower layer (planner, stiffness, dynamics)
and only the validate command and the tests use it.
"""
from __future__ import annotations

import fnmatch
from collections.abc import Callable

from dynamics.errors import InputError
from service.reproductions.case import Case, CaseResult, run_case


def all_cases() -> tuple[Case, ...]:
    """Every case, in report order (names unique)."""
    from service.reproductions import hydraulics, identification, seed000, seed001, thesis_planning, thesis_stiffness
    cases = (thesis_stiffness.CASES + thesis_planning.CASES + hydraulics.CASES + seed001.CASES
             + identification.CASES + seed000.CASES)
    names = [c.name for c in cases]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise RuntimeError(f"duplicate case names: {sorted(dup)}")
    return cases


def select(pattern: str | None) -> tuple[Case, ...]:
    """The cases whose name matches ``pattern`` (a shell pattern such as ``thesis-table*``; without
    ``*?[`` a substring of the name); None: all. No match is a user's mistake (``--only``)."""
    cases = all_cases()
    if pattern is None:
        return cases
    pat = pattern.strip().lower()
    glob = any(ch in pat for ch in "*?[")
    chosen = tuple(c for c in cases if (fnmatch.fnmatchcase(c.name, pat) if glob else pat in c.name))
    if not chosen:
        raise InputError(f"--only {pattern!r}: no case matches; the cases are {', '.join(c.name for c in cases)}",
                         field="--only")
    return chosen


def run_cases(cases: tuple[Case, ...], plots: bool = False,
              progress: Callable[[int, int, CaseResult], None] | None = None) -> tuple[CaseResult, ...]:
    """Run the cases in order; ``progress(i, n, result)`` after each (for the CLI's lines)."""
    out = []
    for i, c in enumerate(cases):
        r = run_case(c, plot=plots and c.figure is not None)
        out.append(r)
        if progress is not None:
            progress(i + 1, len(cases), r)
    return tuple(out)


__all__ = ["Case", "CaseResult", "all_cases", "run_case", "run_cases", "select"]
