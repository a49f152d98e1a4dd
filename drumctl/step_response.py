"""The revolutions that follow a change of drum speed, identified from recorded step changes.

A steady operator ``P(w)`` describes a bed that has turned at ``w`` long enough to forget how it
got there. Right after a change of speed the bed is not that bed yet: stepped up into a
centrifuging speed it locks onto the wall over a few revolutions, stepped down out of one the
ring collapses. Neither is in any steady ``P``: at a centrifuging speed ``P`` is close to the
identity on the ring and knows nothing of how particles get into it.

:class:`StepResponses` holds, for step changes ``a -> b`` between identified speeds that were
recorded in the DEM (a sweep's ``step_<a>to<b>rpm.h5``: the steady bed at ``a``, then ``b``), the
transition counts of each of the first ``J`` revolutions after the step. The surrogate
(:meth:`drumctl.surrogate.SpeedScheduledModel.schedule_matrices`) chooses among them by the
*nearest-bed rule* (the default, at the end) or, with ``step_rule="path"``, by the schedule's
path:

* every revolution's speed stands for its nearest identified speed;
* a revolution whose nearest identified speed differs from the previous revolution's starts a
  step ``a -> b`` between those identified speeds;
* revolution ``j`` (1 ... J) after a recorded step uses that step's ``j``-th operator, whose
  columns without counts (cells the bed did not occupy then) take the steady operator's column;
* a change of speed before the recorded bed of the last step ``c -> a`` had settled at ``a``
  is a step from ``c`` (``c -> a`` then ``a -> b`` counts as ``c -> b``; a return to ``c``
  counts as ``a -> c``): that bed is not the steady bed at ``a`` yet. A ring that has not
  collapsed at a cataracting speed falls off the wall at a slower one as a ring does, not as
  the cataracting bed does. The recorded bed has settled from the first revolution whose
  transitions end within :data:`SETTLED_TV` of the bed observed at ``a``
  (:meth:`StepResponses.settled_after`; never within the record: ``J`` revolutions). In the
  paper drum most steps settle within one to three revolutions (a bed lifted into the ring, a
  ring stepped down to a rolling speed, steps between flowing beds); a ring stepped down to a
  cataracting speed does not within four. Unless a chained step (next rule) recorded the path,
  this holds only while the recorded bed is no nearer (in TV) the steady bed at ``a`` than the
  one at ``c``: a ring two revolutions into forming is mostly a ring, and steps on as one.
  ``step_memory=False`` turns this off;
* such a step from ``c`` taken ``m`` revolutions after ``c -> a`` uses the *chained step*
  ``c -> a`` (``m`` revolutions) ``-> b`` where one was recorded (a sweep's
  ``chain_<c>to<a>x<m>to<b>rpm.h5``: the steady bed at ``c``, ``m`` revolutions at ``a``, then
  ``b``). A ring stepped down to a cataracting speed only partly collapses there, and what the
  rest does at ``b`` is neither the ring's collapse nor the cataracting bed's step: only a record
  of that path shows it. For the change of speed after that, the bed counts as having left the
  speed the previous rule reads it as nearer (``a`` or ``c``): a ring two revolutions into
  forming, brought down to 150 and then on to 40 rpm, is a ring brought down;
* a revolution at a speed ``w`` between identified speeds, in a recorded step ``a -> b``
  (``w`` nearest ``b``), blends that step's operator with the one on the other side of ``w``:
  ``(1 - t) Op(a -> b) + t Q`` with ``t = |w - b| / |b' - b|``, where ``b'`` is the nearest
  speed beyond ``w`` that recorded steps connect, ``Q`` the same revolution of the recorded step
  ``a -> b'``, or the steady operator at ``a`` when ``b' = a`` (a bed that comes down from
  ``a`` only part of the way to ``b`` is partly the bed that stays at ``a``). In the paper drum a
  ring stepped down from 230 to 180 rpm mostly stays on the wall; the step is read as
  210 -> 150, whose recorded ring collapses, and the blend takes half of that collapse and half
  of the steady ring at 210. Without a speed beyond ``w``, or without the recorded step
  ``a -> b'``, the step's own operator is used (:meth:`StepResponses.blend_partner`). A blend
  of two column-stochastic operators is one, so the surrogate stays linear in the
  distribution. ``step_blend=False`` turns this off;
* a step that was not recorded takes a stand-in: the recorded step *into the same speed from
  the same side* (up or down) whose start speed is nearest (:meth:`StepResponses.stand_in`).
  What a bed does in its first revolutions at ``b`` depends mostly on ``b`` and on whether it
  arrives from a slower or a faster flow (a bed lifted into the ring, a ring collapsing), less on
  how far it came. Without such a record, and after the first ``J`` revolutions, the steady
  operator is used;
* :meth:`~drumctl.surrogate.SpeedScheduledModel.unrecorded_steps` lists every step that was
  not recorded and what stood in for it, so that the fallback is stated, never silent.

For a given schedule this is still one matrix per revolution: the surrogate stays a linear map of
the distribution.

The *nearest-bed rule* (``step_rule="nearest-bed"``, the default) replaces the path and its
memory with the bed itself: every revolution at an identified speed ``b`` uses the recorded
revolution at ``b`` (the steady operator, or revolution ``j`` of any recorded or chained step
into ``b``) whose bed at its start is nearest in TV the bed the surrogate predicts for that
revolution; a speed between identified ones blends the choices at the two around it in
proportion to the distance. A bed that no recorded revolution started from takes the nearest
one: a ring one revolution into forming, brought down, uses the record whose bed was most like
it, whatever path led there. The beds are predicted from the bed the schedule starts from (at
rest, the steady bed at ``previous_rpm``, or the steady bed at the first speed), not from the
distribution simulated, so the map stays linear. With ``bed_records=k`` (by default 2,
:data:`drumctl.surrogate.BED_RECORDS`) the rule blends the ``k`` recorded revolutions whose
beds are nearest the predicted one, weighted inversely to
their distances (a record whose bed is the predicted one takes all the weight): a bed between
two records (a bed running at 120 rpm stepped up, between the recorded steps from 100 and 150
rpm) takes some of each, and the noise of one record (one start per particle in its first
revolution) is averaged with another's.
:meth:`~drumctl.surrogate.SpeedScheduledModel.nearest_bed_records` names the record of every
revolution and how far its bed was from the predicted one. The start-up's revolutions after
the first (a sweep's ``startup_<rpm>rpm.h5`` holds as many as a step run) are records too,
where the bed at their start had not settled (farther than :data:`SETTLED_TV` from the steady
bed): a bed lifted from rest into cataracting is not yet any bed a step run started from.
Where it had settled, the steady operator stands for it, from far more transitions than one
start per particle. While a schedule from rest holds its first speed, its revolutions are the
start-up's own, interpolated between the recorded start-ups around that speed (a sweep records
start-ups between identified speeds where neighbouring ones differ) until the bed there has
settled; the rule above takes over after the first change of speed (``startup_revolutions``
of :meth:`~drumctl.surrogate.SpeedScheduledModel.simulate`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from drumctl.errors import ValidationError
from drumctl.stochastic import tv_distance

SETTLED_TV = 0.07
"""Total-variation distance from the bed observed at a speed within which the bed of a recorded
step counts as settled there. Looser than a schedule target's 0.05: a ring's recorded beds
differ from its steady bed by nearly that much from one revolution to the next, and a tighter
tolerance reads a ring that has formed as one still forming (a step out of it is then read as
a step from the speed below)."""


def filled_operator(counts, steady) -> np.ndarray:
    """The column-stochastic operator of recorded counts ``C[to, from]``; columns without counts
    (cells the bed did not occupy) take the column of ``steady``.

    Parameters
    ----------
    counts : ndarray, shape (n, n)
    steady : ndarray, shape (n, n)
        The steady operator at the record's speed.
    """
    C = np.asarray(counts, dtype=float)
    total = C.sum(axis=0)
    seen = total > 0
    return np.where(seen[None, :], C / np.where(seen, total, 1.0)[None, :], steady)


@dataclass(frozen=True, eq=False)
class StepResponses:
    """Transition counts of the revolutions after recorded step changes of the drum speed.

    Attributes
    ----------
    pairs : ndarray, shape (M, 2)
        ``(from_rpm, to_rpm)`` of every recorded step, between identified speeds: the steady
        bed at ``from_rpm`` stepped to ``to_rpm``.
    counts : ndarray, shape (M, J, n, n)
        ``C[m, j, to, from]``: transitions that start in revolution ``j + 1`` after step ``m``.
    via : ndarray, shape (M, 2), optional
        ``(via_rpm, revolutions)`` of a chained step: the steady bed at ``from_rpm`` turned
        ``revolutions`` (1 ... J - 1) at ``via_rpm``, then stepped to ``to_rpm``;
        ``(nan, 0)`` for a step from the steady bed (the default for every row).
    """

    pairs: np.ndarray
    counts: np.ndarray
    via: np.ndarray | None = None

    def __post_init__(self):
        pairs = np.asarray(self.pairs, dtype=float)
        C = np.asarray(self.counts, dtype=float)
        if pairs.ndim != 2 or pairs.shape[1] != 2 or pairs.shape[0] == 0:
            raise ValidationError(f"pairs has shape {pairs.shape}; (M, 2) with M >= 1 "
                                  "(from_rpm, to_rpm) is required")
        if not np.all(np.isfinite(pairs)) or np.any(pairs[:, 0] == pairs[:, 1]):
            raise ValidationError("pairs must be finite steps between two different speeds")
        via = np.tile([np.nan, 0.0], (pairs.shape[0], 1)) if self.via is None \
            else np.asarray(self.via, dtype=float)
        if via.shape != pairs.shape:
            raise ValidationError(f"via has shape {via.shape}; {pairs.shape} (via_rpm, "
                                  "revolutions) is required, one row per step")
        chained = via[:, 1] != 0
        if not np.all(np.isnan(via[~chained, 0])) or not np.all(np.isfinite(via[chained])) \
                or np.any(via[chained, 1] < 1) or np.any(via[:, 1] != np.round(via[:, 1])) \
                or np.any(via[chained, 0] == pairs[chained, 0]) \
                or np.any(via[chained, 0] == pairs[chained, 1]):
            raise ValidationError("via rows must be (nan, 0) for a step from the steady bed, or "
                                  "(via_rpm, revolutions >= 1) with via_rpm another speed than "
                                  "the step's two")
        keys = {(float(a), float(b)) + ((float(v), int(r)) if r else ())
                for (a, b), (v, r) in zip(pairs, via)}
        if len(keys) != pairs.shape[0]:
            raise ValidationError("steps must be distinct (sum the counts of runs of one step)")
        if C.ndim != 4 or C.shape[0] != pairs.shape[0] or C.shape[2] != C.shape[3] \
                or C.shape[1] == 0:
            raise ValidationError(f"counts has shape {C.shape}; ({pairs.shape[0]}, J, n, n) "
                                  "with J >= 1 is required (one block per step)")
        if not np.all(np.isfinite(C)) or C.min(initial=0.0) < 0:
            raise ValidationError("counts has negative or non-finite entries")
        if np.any(via[:, 1] >= C.shape[1]):
            raise ValidationError(f"via revolutions must be below the {C.shape[1]} recorded "
                                  "revolutions: after those the surrogate forgets the step")
        for a in (pairs, C, via):
            a.setflags(write=False)
        object.__setattr__(self, "pairs", pairs)
        object.__setattr__(self, "counts", C)
        object.__setattr__(self, "via", via)

    @property
    def revolutions(self) -> int:
        """Revolutions ``J`` after a step that have their own operator."""
        return self.counts.shape[1]

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return self.counts.shape[2]

    def index(self, from_rpm: float, to_rpm: float) -> int | None:
        """Row of the recorded step ``from_rpm -> to_rpm`` (exact identified speeds), or None.

        Parameters
        ----------
        from_rpm, to_rpm : float
            The speeds, rpm.
        """
        hit = np.flatnonzero((self.pairs[:, 0] == from_rpm) & (self.pairs[:, 1] == to_rpm)
                             & (self.via[:, 1] == 0))
        return int(hit[0]) if hit.size else None

    def chained(self, from_rpm: float, via_rpm: float, revolutions: int,
                to_rpm: float) -> int | None:
        """Row of the recorded chained step: the steady bed at ``from_rpm``, ``revolutions`` at
        ``via_rpm``, then ``to_rpm`` (exact identified speeds), or None.

        Parameters
        ----------
        from_rpm, via_rpm, to_rpm : float
            The speeds, rpm.
        revolutions : int
            Revolutions at ``via_rpm``.
        """
        hit = np.flatnonzero((self.pairs[:, 0] == from_rpm) & (self.pairs[:, 1] == to_rpm)
                             & (self.via[:, 0] == via_rpm) & (self.via[:, 1] == revolutions))
        return int(hit[0]) if hit.size else None

    def stand_in(self, from_rpm: float, to_rpm: float) -> int | None:
        """Row of the recorded step into ``to_rpm`` from the same side as ``from_rpm`` whose
        start speed is nearest ``from_rpm`` (ties: the lower), or None.

        Parameters
        ----------
        from_rpm, to_rpm : float
            The step that was not recorded, rpm.
        """
        up = to_rpm > from_rpm
        rows = [m for m, (a, b) in enumerate(self.pairs)
                if b == to_rpm and (b > a) == up and self.via[m, 1] == 0]
        if not rows:
            return None
        return min(rows, key=lambda m: (abs(self.pairs[m, 0] - from_rpm), self.pairs[m, 0]))

    def operator(self, m: int, j: int, steady: np.ndarray) -> np.ndarray:
        """The operator of revolution ``j + 1`` after step ``m``; columns without counts take
        the column of ``steady`` (the steady operator at the step's speed).

        Parameters
        ----------
        m : int
            Row of the step (:meth:`index`).
        j : int
            Revolutions since the step, minus one (0 ... J - 1).
        steady : ndarray, shape (n, n)
            The steady operator that fills the columns without counts.
        """
        return filled_operator(self.counts[m, j], steady)

    def blend_partner(self, m: int, rpm: float) -> tuple[float, int | None] | None:
        """What revolutions of step ``m`` at ``rpm``, not its target, blend with (the rule of
        :mod:`drumctl.step_response`).

        Parameters
        ----------
        m : int
            Row of the step ``a -> b`` (:meth:`index`), ``b`` the identified speed nearest
            ``rpm``.
        rpm : float
            The revolution's speed, rpm.

        Returns
        -------
        (float, int or None) or None
            ``(t, row)``: the weight ``t`` of the partner and the row of the recorded step
            ``a -> b'`` (``b'`` the nearest speed of a recorded step beyond ``rpm`` from
            ``b``), or ``(t, None)`` when ``b'`` is ``a`` (the partner is the steady operator
            at ``a``). None when ``rpm`` is ``b``, when no such ``b'`` exists, or when
            ``a -> b'`` was not recorded: the step's own operator is used.
        """
        a, b = (float(x) for x in self.pairs[m])
        w = float(rpm)
        if w == b:
            return None
        speeds = self._step_speeds
        beyond = speeds[speeds > b] if w > b else speeds[speeds < b]
        if beyond.size == 0:
            return None
        other = float(beyond.min() if w > b else beyond.max())
        t = abs(w - b) / abs(other - b)  # <= 1: b' lies beyond w, and w is nearest b
        if other == a:
            return t, None
        row = self.index(a, other)
        return None if row is None else (t, row)

    @cached_property
    def _step_speeds(self) -> np.ndarray:
        # every speed a recorded step starts or ends at, sorted
        return np.unique(self.pairs)

    def settled_after(self, m: int, steady_bed, tol: float = SETTLED_TV) -> int:
        """Revolutions after step ``m`` until its recorded bed has settled at the new speed.

        Parameters
        ----------
        m : int
            Row of the step (:meth:`index`).
        steady_bed : array_like, shape (n,)
            The bed observed turning steadily at the step's new speed.
        tol : float
            Total-variation distance that counts as settled.

        Returns
        -------
        int
            The first ``j`` (1 ... J) for which the transitions of revolution ``j`` end within
            ``tol`` of ``steady_bed`` (they end one revolution later: the bed after ``j``
            revolutions); ``J`` if none does.
        """
        bed = np.asarray(steady_bed, dtype=float)
        return next((j + 1 for j in range(self.revolutions) if self._ends_within(m, j, bed, tol)),
                    self.revolutions)

    def _ends_within(self, m: int, j: int, bed: np.ndarray, tol: float) -> bool:
        # the transitions of revolution j + 1 end within tol of bed
        arrivals = self.counts[m, j].sum(axis=1)
        total = arrivals.sum()
        return bool(total > 0 and tv_distance(arrivals / total, bed) <= tol)

    def bed_after(self, m: int, revolutions: int) -> np.ndarray:
        """The recorded bed of step ``m`` after ``revolutions`` (1 ... J): where the
        transitions of that revolution end, as shares per cell (uniform without counts).

        Parameters
        ----------
        m : int
            Row of the step.
        revolutions : int
            Revolutions since the step.
        """
        arrivals = self.counts[m, revolutions - 1].sum(axis=1)
        total = arrivals.sum()
        return arrivals / total if total > 0 else np.full(self.n_cells, 1.0 / self.n_cells)

    def never_settles(self, m: int, steady_bed, tol: float = SETTLED_TV) -> bool:
        """Whether the recorded bed of step ``m`` has not settled at the new speed within its
        ``J`` revolutions (a ring stepped down to a cataracting speed, say): it stays between
        the two steady beds, and what a change of speed in any of them does is known only from
        a chained step (the rules above).

        Parameters
        ----------
        m : int
            Row of the step (:meth:`index`).
        steady_bed, tol
            As in :meth:`settled_after`.
        """
        bed = np.asarray(steady_bed, dtype=float)
        return not any(self._ends_within(m, j, bed, tol) for j in range(self.revolutions))

    def describe(self) -> str:
        """One line per recorded step: the speeds and the transitions counted."""
        return "\n".join(f"step {self.label(m)}: {self.revolutions} revolutions, "
                         f"{int(self.counts[m].sum())} transitions"
                         for m in range(self.pairs.shape[0]))

    def label(self, m: int) -> str:
        """The path of step ``m`` in words: ``"210 -> 150 rpm"``, or for a chained step
        ``"210 -> 150 rpm (2 revolutions) -> 100 rpm"``.

        Parameters
        ----------
        m : int
            Row of the step.
        """
        (a, b), (v, r) = self.pairs[m], self.via[m]
        if not r:
            return f"{a:g} -> {b:g} rpm"
        return f"{a:g} -> {v:g} rpm ({r:g} revolution{'' if r == 1 else 's'}) -> {b:g} rpm"
