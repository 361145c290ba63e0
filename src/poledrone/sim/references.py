"""Position references (thesis 5.2.2): a set-point or a circle at constant height."""

from __future__ import annotations

import numpy as np

from ..config.reference import CircleReference, SetpointReference


def reference_positions(reference: SetpointReference | CircleReference, t: np.ndarray) -> np.ndarray:
    """Reference position at times ``t``.

    Parameters
    ----------
    reference : the configured reference
    t : (N,) array — s

    Returns
    -------
    r : (N, 3) array — x_ref, y_ref, z_ref in m (velocity references are zero)
    """
    t = np.asarray(t, float)
    if isinstance(reference, SetpointReference):
        return np.broadcast_to(np.asarray(reference.position, float), (t.size, 3)).copy()
    cx, cy = reference.center
    w, rad = reference.omega, reference.radius
    return np.column_stack([cx + rad * np.sin(w * t), cy + rad * np.cos(w * t), np.full(t.size, reference.height)])
