# mypy reads this instead of casadi's own stubs: casadi's SX, MX and DM do not type-check against one
# another (SX * MX is an error there) while this code writes one formula for all three (dynamics.expr.Expr),
# so casadi is checked as an untyped import (every name Any), as the mypy config in pyproject.toml says.
from typing import Any

def __getattr__(name: str) -> Any: ...
