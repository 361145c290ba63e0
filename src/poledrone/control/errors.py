"""How a design fails: :class:`DesignError`, and third-party numerics kept quiet.

:func:`quiet_numerics` runs scipy's (or python-control's) numerics without leaking their
warnings and turns a numeric failure into a :class:`DesignError`; the design
(:mod:`.design`) and the LQR solution (:mod:`.lqr`) share both.
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager

import numpy as np


class DesignError(Exception):
    """A valid config whose controller or observer cannot be designed (exit code 1)."""


@contextmanager
def quiet_numerics(what: str):
    """Run third-party numerics without leaking their warnings; a numeric failure is a DesignError.

    Parameters
    ----------
    what : str
        The step, for the message: ``"{what} failed numerically (...)"``.

    Yields
    ------
    list of str
        The warnings' first lines, filled in when the block ends, for the caller to judge
        (placement warnings of python-control, for instance, are about robustness, not accuracy).

    Raises
    ------
    DesignError
        The block raised a ValueError, ArithmeticError or LinAlgError.
    """
    caught: list[str] = []
    with warnings.catch_warnings(record=True) as record, np.errstate(all="ignore"):
        warnings.simplefilter("always")
        try:
            yield caught
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise DesignError(f"{what} failed numerically ({' '.join(str(exc).split())[:200]})") from None
        finally:
            caught.extend(str(w.message).splitlines()[0] for w in record if str(w.message))
