"""Type aliases for annotations only (no behaviour).

- ``Expr``: a CasADi matrix expression, symbolic (SX, MX) or numeric (DM). Functions annotated
  with it build CasADi graphs and accept any of the three.
- ``ArrayOrExpr``: an argument that may be a CasADi expression, a float or an ndarray; used where
  the same formula serves the NLP (SX/MX) and numerical evaluation (floats/arrays). Not numpy's
  ``ArrayLike``: that includes strings and nested sequences, on which the formulas' arithmetic
  is not defined.
- ``VectorOrExpr``: the same for a vector or matrix argument (a CasADi expression or an ndarray,
  never a float): one that is indexed, transposed or multiplied as a matrix.
"""
from __future__ import annotations

from typing import TypeAlias

import casadi as ca
import numpy as np

Expr: TypeAlias = ca.SX | ca.MX | ca.DM
ArrayOrExpr: TypeAlias = ca.SX | ca.MX | ca.DM | np.ndarray | float
VectorOrExpr: TypeAlias = ca.SX | ca.MX | ca.DM | np.ndarray
