"""Type aliases for annotations only (no behaviour).

- ``Expr``: a CasADi matrix expression, symbolic (SX, MX) or numeric (DM). Functions annotated
  with it build CasADi graphs and accept any of the three.
- ``ArrayOrExpr``: an argument that may be a CasADi expression or anything numpy converts to an
  array (floats, sequences, ndarrays); used where the same formula serves the NLP (SX/MX) and
  numerical evaluation (floats/arrays).
"""
from __future__ import annotations

from typing import TypeAlias

import casadi as ca
from numpy.typing import ArrayLike

Expr: TypeAlias = ca.SX | ca.MX | ca.DM
ArrayOrExpr: TypeAlias = ca.SX | ca.MX | ca.DM | ArrayLike
