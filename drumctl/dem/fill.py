"""Random filling of the drum without overlaps (random sequential addition on a cell grid).

Random numbers come from a :class:`numpy.random.Generator` outside the kernel: the kernel only
accepts or rejects candidate centres in order, so a seed reproduces the fill exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drumctl.errors import ValidationError

FILL_SOLID_FRACTION = 0.25
"""Solid fraction of the loose random fill (random sequential addition jams near 0.38); when
the fill stalls the region grows upwards, one diameter at a time."""

MAX_FILL_SOLID_FRACTION = 0.36
"""Highest solid fraction the random fill attempts when the whole drum is needed."""


@njit(cache=True)
def _rsa_accept(cand, cand_r, n_target, out, out_r, n_have, head, nxt, x0, cs, cs_z, ncx, ncy,
                ncz, periodic, length):
    """Accept candidates in order if they overlap nothing accepted; returns the new count."""
    half = 0.5 * length
    for c in range(cand.shape[0]):
        if n_have >= n_target:
            break
        x = cand[c, 0]
        y = cand[c, 1]
        z = cand[c, 2]
        r = cand_r[c]
        cx = min(max(int((x - x0) / cs), 0), ncx - 1)
        cy = min(max(int((y - x0) / cs), 0), ncy - 1)
        cz = min(max(int(z / cs_z), 0), ncz - 1)
        ok = True
        for oz in range(-1, 2):
            zz = cz + oz
            if periodic:
                zz = zz % ncz
            elif zz < 0 or zz >= ncz:
                continue
            for oy in range(-1, 2):
                yy = cy + oy
                if yy < 0 or yy >= ncy:
                    continue
                for ox in range(-1, 2):
                    xx = cx + ox
                    if xx < 0 or xx >= ncx:
                        continue
                    p = head[(zz * ncy + yy) * ncx + xx]
                    while p >= 0:
                        dx = out[p, 0] - x
                        dy = out[p, 1] - y
                        dz = out[p, 2] - z
                        if periodic:
                            if dz > half:
                                dz -= length
                            elif dz < -half:
                                dz += length
                        s = out_r[p] + r
                        if dx * dx + dy * dy + dz * dz < s * s:
                            ok = False
                            break
                        p = nxt[p]
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            out[n_have, 0] = x
            out[n_have, 1] = y
            out[n_have, 2] = z
            out_r[n_have] = r
            cell = (cz * ncy + cy) * ncx + cx
            nxt[n_have] = head[cell]
            head[cell] = n_have
            n_have += 1
    return n_have


def _segment_area(R: float, h: float) -> float:
    """Area of the part of a circle of radius R below the height h (h in [-R, R])."""
    h = min(max(h, -R), R)
    return R * R * math.acos(-h / R) + h * math.sqrt(max(R * R - h * h, 0.0))


def random_fill(scene, radii: np.ndarray, rng: np.random.Generator, *,
                gap: float = 1e-3) -> np.ndarray:
    """Random non-overlapping centres, shape (N, 3), in the lower part of the drum.

    The fill region is the circular segment of the drum (minus one radius from the wall) below
    the height that gives a loose solid fraction :data:`FILL_SOLID_FRACTION`; the bed then
    settles from there under gravity. Particles are numbered by cell (bottom up) so that
    neighbours are close in memory.

    Parameters
    ----------
    scene : Scene
        The drum.
    radii : ndarray, shape (N,)
        Particle radii, m.
    rng : numpy.random.Generator
        The random source.
    gap : float
        Relative clearance: particles and walls are kept ``(1 + gap)`` times their size apart.

    Raises
    ------
    ValidationError
        If the particles do not fit at :data:`MAX_FILL_SOLID_FRACTION` of the whole drum.
    """
    n = radii.shape[0]
    rmax = float(radii.max())
    R = scene.drum.radius
    L = scene.drum.length
    periodic = scene.drum.axial == "periodic"
    r_in = R - rmax * (1.0 + gap)
    z_lo, z_hi = (0.0, L) if periodic else (rmax * (1.0 + gap), L - rmax * (1.0 + gap))
    z_span = max(z_hi - z_lo, 0.0)
    solid = float(np.sum(4.0 / 3.0 * np.pi * radii**3))
    need_area = solid / FILL_SOLID_FRACTION / max(z_span, 1e-300)
    full = math.pi * r_in * r_in
    if need_area >= full:
        if solid / (full * max(z_span, 1e-300)) > MAX_FILL_SOLID_FRACTION or z_span <= 0.0:
            raise ValidationError(
                f"particles.count = {n} cannot be placed at random in the drum: the fill would "
                f"need a solid fraction of {solid / (full * max(z_span, 1e-300)):.2f}, above "
                f"{MAX_FILL_SOLID_FRACTION}; use fewer particles or a larger drum")
        h_top = r_in
    else:
        lo, hi = -r_in, r_in
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if _segment_area(r_in, mid) < need_area:
                lo = mid
            else:
                hi = mid
        h_top = hi
    cs = 2.0 * rmax * (1.0 + gap)
    ncx = max(1, int(math.ceil(2.0 * R / cs)))
    if periodic:
        ncz = max(1, int(L // cs))  # cells must tile the period exactly
    else:
        ncz = max(1, int(math.ceil(L / cs)))
    cs_z = max(cs, L / ncz)
    head = np.full(ncx * ncx * ncz, -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)
    out = np.empty((n, 3))
    out_r = np.empty(n)
    have = 0
    tries = 0
    while have < n:
        tries += 1
        if tries > 400:
            raise ValidationError(
                f"particles.count = {n}: the random fill stalled at {have} particles; use "
                "fewer particles or a larger drum")
        area_box = 2.0 * r_in * (h_top + r_in)
        frac_in = _segment_area(r_in, h_top) / area_box
        m = int(1.3 * (n - have) / frac_in) + 256
        x = rng.uniform(-r_in, r_in, m)
        y = rng.uniform(-r_in, h_top, m)
        z = rng.uniform(z_lo, z_hi, m)
        keep = x * x + y * y <= r_in * r_in
        if periodic:
            z = np.where(z >= L, 0.0, z)
        cand = np.ascontiguousarray(np.stack([x[keep], y[keep], z[keep]], axis=1))
        # candidates carry the largest radius, so any radius order is overlap-free
        cand_r = np.full(cand.shape[0], rmax * (1.0 + gap))
        before = have
        have = _rsa_accept(cand, cand_r, n, out, out_r, have, head, nxt, -R, cs, cs_z, ncx, ncx,
                           ncz, periodic, L)
        if have < n and have - before < 0.02 * cand.shape[0]:
            h_top = min(r_in, h_top + 2.0 * rmax)  # nearly jammed: give the fill more room
    # number particles by cell, bottom-up, for memory locality in the force loop
    cell = (np.floor((out[:, 1] + R) / cs) * 1e6 + np.floor((out[:, 0] + R) / cs) * 1e3
            + np.floor(out[:, 2] / cs_z))
    order = np.argsort(cell, kind="stable")
    return np.ascontiguousarray(out[order])
