"""porosurrogate: full-order, reduced-order and surrogate models of poroelastic bearings."""

import os as _os

# MKL's spin-wait costs a third of the time on 2 cores (DESIGN.md section 5)
_os.environ.setdefault("KMP_BLOCKTIME", "0")

__version__ = "0.1.0"
