"""The surrogate as a linear system for python-control: the linearisation about steady
operation, in deviation coordinates, and reduced by balanced truncation.

``x(k+1) = A x(k) + B u(k)``, ``y = C x`` with ``A = P(rpm)`` and ``B = dP/dw(rpm) @ S̄`` (S̄ the
stationary distribution at rpm): the input ``u`` is a small speed change in rpm about the
operating point, the state the deviation of the cell fractions from S̄. The raw model keeps the
eigenvalue 1 of P (mass is conserved); :func:`statespace` with ``deviation=True`` writes it on
the sum-zero subspace of the live cells (:func:`drumctl.reduce.deviation_system`), where it is
asymptotically stable for an ergodic bed, so gramians, ``dlqr`` and balanced truncation
(:func:`reduced`) apply. python-control is imported when a function is called (this module is
not named ``control`` so that it never shadows python-control's ``control`` in user code).
"""

from __future__ import annotations

import numpy as np

from drumctl.reduce import balanced_truncation, deviation_system
from drumctl.regions import check_outputs


def statespace(model, rpm, outputs=None, *, method: str | None = None,
               deviation: bool = False, S0=None):
    """Linearisation of the surrogate about steady operation at ``rpm``, discrete time.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    rpm : float
        The operating point, rpm.
    outputs : array_like, shape (p, n), optional
        Output matrix C (e.g. :func:`drumctl.regions.groups`); default: every cell.
    method : str, optional
        Interpolation rule (default: the model's).
    deviation : bool
        Return the system in deviation coordinates on the sum-zero subspace instead (see
        :func:`drumctl.reduce.deviation_system`): the eigenvalue 1 of P, and the isolated
        self-loops of unvisited cells, are removed, so the system is asymptotically stable
        for an ergodic bed and gramians, ``dlqr`` and balanced truncation apply.
    S0 : array_like, shape (n,), optional
        Only when P(rpm) has several closed classes: the start whose long-run limit is the
        operating point S̄.

    Returns
    -------
    control.StateSpace
        With ``dt=1`` (one step = ``model.lag_revolutions`` revolutions).
    """
    import control

    method = model.resolve_method(method)
    A = model.P(rpm, method=method)
    sbar = model.stationary(rpm, method=method, S0=S0)
    B = (model.dP(rpm, method=method) @ sbar)[:, None]
    n = model.n_cells
    C = np.eye(n) if outputs is None else check_outputs(outputs, n)
    if deviation:
        dev = deviation_system(A, B, C)
        A, B, C = dev.A, dev.B, dev.C
    return control.StateSpace(A, B, C, np.zeros((C.shape[0], 1)), dt=1)


def reduced(model, rpm, r: int, outputs=None, *, method: str | None = None, S0=None):
    """Balanced truncation of the deviation model at ``rpm`` to ``r`` states.

    Parameters
    ----------
    model, rpm, outputs, method, S0
        As in :func:`statespace`.
    r : int
        States kept from the stable part.

    Returns
    -------
    drumctl.reduce.ReducedSystem
        ``.statespace()`` gives the ``control.StateSpace``; ``.error_bound`` bounds the
        H-infinity error against :func:`statespace` with ``deviation=True`` (the same transfer
        function as the full model).
    """
    full = statespace(model, rpm, outputs, method=method, deviation=True, S0=S0)
    return balanced_truncation(full.A, full.B, full.C, full.D, r=r)
