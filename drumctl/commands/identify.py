"""``drumctl identify`` (trajectory -> TransitionModel) and ``drumctl analyze`` (model -> numbers
and figures)."""

from __future__ import annotations

import math
from pathlib import Path

from drumctl.commands import add_force, flag_names, prepare_outputs
from drumctl.errors import ValidationError


def register(sub) -> None:
    p = sub.add_parser(
        "identify", help="estimate the Markov operator P from a trajectory",
        description="Assign particle positions of a drumctl trajectory file to cells, count "
                    "transitions over one lag and write P with its counts (kind "
                    "'transition_model').")
    p.add_argument("trajectory", metavar="RUN.h5", type=Path, nargs="+",
                   help="a drumctl trajectory file, or LIGGGHTS/LAMMPS dump files with --dump")
    p.add_argument("--dump", action="store_true",
                   help="read LIGGGHTS/LAMMPS 'dump custom' text files (id x y z ...; needs "
                        "--samples-per-revolution and --diameter)")
    p.add_argument("--samples-per-revolution", type=int, default=None, metavar="SPR",
                   help="frames per drum revolution in the dump")
    p.add_argument("--rpm", type=float, default=None, help="drum speed of the dump")
    p.add_argument("--axis", choices=("x", "y", "z"), default="z", help="drum axis in the dump")
    p.add_argument("-o", "--output", metavar="MODEL.h5", type=Path, required=True)
    p.add_argument("--grid", default="paper",
                   help="paper (88 cells, default), square:NX or square:NXxNY, "
                        "polar:RINGSxSECTORS")
    p.add_argument("--diameter", type=float, default=None,
                   help="drum diameter in m (default: from the trajectory's scene)")
    p.add_argument("--lag", default="1rev",
                   help="step of the chain: revolutions ('1rev', '0.5rev') or samples ('10')")
    p.add_argument("--mode", choices=("sliding", "strided"), default="sliding",
                   help="sliding: every start sample; strided: non-overlapping windows "
                        "(paper eq. 8)")
    p.add_argument("--at-rpm", type=float, default=None,
                   help="count only transitions starting while the drum turns at this speed "
                        "(scheduled runs)")
    p.add_argument("--drop-outside", action="store_true",
                   help="ignore positions outside the drum instead of stopping")
    p.add_argument("--ck", type=int, default=0, metavar="K",
                   help="also print a Chapman-Kolmogorov test up to K lags")
    add_force(p)
    p.set_defaults(func=_identify)

    a = sub.add_parser(
        "analyze", help="print modes, CDI with interval, sigma1 and regime of a model",
        description="Eigen modes (r, omega), collective dynamics index with its interval "
                    "(and the posterior summaries beside it), SVD of P - I, stationary "
                    "distribution and a regime guess for a transition model file.")
    a.add_argument("model", metavar="MODEL.h5", type=Path)
    a.add_argument("--modes", type=int, default=8, help="modes to list (default 8)")
    a.add_argument("--level", type=float, default=0.95,
                   help="level of the intervals (default 0.95)")
    a.add_argument("--samples", type=int, default=1000,
                   help="posterior samples for the intervals (default 1000)")
    a.add_argument("--seed", type=int, default=0,
                   help="seed of the resamples and posterior samples")
    a.add_argument("--plots", metavar="DIR", type=Path, default=None,
                   help="write u1 map, eigenvalues and P heat map as PNG files here")
    add_force(a)
    a.set_defaults(func=_analyze)


_IDENTIFY_FLAGS = {"grid": "--grid", "lag": "--lag", "diameter": "--diameter", "k_max": "--ck",
                   "drop_outside": "--drop-outside", "samples_per_revolution":
                   "--samples-per-revolution", "axis": "--axis", "mode": "--mode"}


def _identify(args) -> int:
    if args.ck < 0:
        raise ValidationError(f"--ck {args.ck} is not allowed: it must be >= 0 (0: no test)")
    prepare_outputs([("-o", args.output)], args.force)
    with flag_names(**_IDENTIFY_FLAGS):
        return _estimate(args)


def _estimate(args) -> int:
    import numpy as np

    from drumctl.cells import CellGrid
    from drumctl.markov import chapman_kolmogorov, estimate_from_trajectory, parse_lag
    from drumctl.trajectory import Trajectory, read_liggghts_dump

    if args.dump:
        if args.samples_per_revolution is None or args.diameter is None:
            raise ValidationError("--dump needs --samples-per-revolution and --diameter")
        traj = read_liggghts_dump(args.trajectory, args.samples_per_revolution, rpm=args.rpm,
                                  axis=args.axis)
    else:
        if len(args.trajectory) != 1:
            raise ValidationError(f"{len(args.trajectory)} files given; one drumctl "
                                  "trajectory, or several dump files with --dump")
        traj = Trajectory.read(args.trajectory[0])
    diameter = args.diameter
    if diameter is None:
        if traj.scene is None:
            raise ValidationError(f"{args.trajectory[0]} carries no scene; pass --diameter")
        diameter = traj.scene.drum.diameter
    grid = CellGrid.from_spec(args.grid, diameter)
    lag = parse_lag(args.lag, traj.samples_per_revolution)
    mask = None
    if args.at_rpm is not None:
        mask = np.isclose(traj.rpm, args.at_rpm, rtol=1e-9, atol=1e-9)
        if not mask.any():
            speeds = ", ".join(f"{v:g}" for v in np.unique(traj.rpm)[:10])
            raise ValidationError(f"--at-rpm {args.at_rpm:g}: the run never turns at that "
                                  f"speed (speeds in the file: {speeds})")
    model = estimate_from_trajectory(traj, grid, lag, mode=args.mode,
                                     drop_outside=args.drop_outside, start_mask=mask)
    if args.at_rpm is not None:
        model = _with_rpm(model, args.at_rpm)
    model.write(args.output)
    print(model.summary())
    print(f"wrote {args.output}")
    if args.ck:
        cells = grid.assign(traj.cross_section, drop_outside=args.drop_outside)
        print(chapman_kolmogorov(cells, lag, args.ck, mode=args.mode, n_cells=grid.n_cells,
                                 rng=0).table())
    return 0


def _with_rpm(model, rpm):
    from dataclasses import replace

    return replace(model, rpm=rpm, meta=dict(model.meta))


def _analyze(args) -> int:
    import numpy as np

    from drumctl import analysis as an
    from drumctl.markov import TransitionModel

    if args.samples < 10:
        raise ValidationError(f"--samples {args.samples}: at least 10 are needed")
    if not 0 < args.level < 1:
        raise ValidationError(f"--level {args.level}: it must lie in (0, 1)")
    if args.seed < 0:
        raise ValidationError(f"--seed {args.seed}: it must be >= 0")
    model = TransitionModel.read(args.model)
    if args.plots is not None:
        prepare_outputs([("--plots", args.plots / name) for name in _PLOT_NAMES], args.force)
    print(model.summary())
    active = model.active
    left_out = model.n_cells - active.size
    m = an.eigen_modes(model.P[np.ix_(active, active)]) if active.size else model.eigen
    k = max(0, min(args.modes, m.r.size))
    note = (f"; {left_out} cells without transitions left out, each a mode r = 1, omega = 0"
            if left_out else "")
    print(f"\nleading modes (of {m.r.size}{note}):")
    print(f"{'#':>3} {'r':>9} {'omega':>9} {'condition':>10}")
    for i in range(k):
        print(f"{i + 1:>3} {m.r[i]:9.5f} {m.omega[i]:9.5f} {m.condition[i]:10.3g}")
    pct = f"{100 * args.level:g}%"
    if model.unit_counts is not None:
        est = model.cdi_estimate(args.level, rng=args.seed)
        print(f"\nCDI = {est.value:.4f} +- {est.halfwidth:.4f}  ({pct} interval {est.low:.4f} "
              f".. {est.high:.4f}: finite-data bias removed, particles and revolutions "
              f"resampled {est.n_resamples} times, Student's t with {est.dof:.1f} degrees of "
              "freedom)")
    else:
        print(f"\nCDI (eq. 19 of the estimated P) = {model.cdi:.4f}: this model carries no "
              "unit counts, so there is no headline interval (identify it again from its "
              "trajectory)")
    summary = model.cdi_summary(args.level, args.samples, args.seed)
    print(f"  other estimators: eq. 19 of the estimated P {summary.value:.4f} (bias included); "
          f"posterior median {summary.median:.4f} ({pct} {summary.low:.4f} .. "
          f"{summary.high:.4f}); resolved modes (r > {summary.noise_radius:.3g}) "
          f"{summary.resolved:.4f}")
    sigma, U = model.spatial
    # Posterior samples of sigma1 carry the finite-data noise once more (their median lies off
    # the estimate, as the CDI's does), so their quantiles need not hold it: the spread of the
    # samples about their median is put about the estimate instead.
    draws = model.posterior.apply(lambda p: an.singular_values(p)[0], min(args.samples, 300),
                                  args.seed)
    lo_q, hi_q = (1.0 - args.level) / 2.0, (1.0 + args.level) / 2.0
    q_lo, q_med, q_hi = np.quantile(draws, [lo_q, 0.5, hi_q])
    s_lo, s_hi = sigma[0] - (q_med - q_lo), sigma[0] + (q_hi - q_med)
    print(f"sigma1 = {sigma[0]:.4f}  ({pct} posterior spread about it {s_lo:.4f} .. "
          f"{s_hi:.4f})")
    slem = an.slem(model.P)
    mix = an.mixing_time(model.P)
    mix_txt = "inf" if math.isinf(mix) else f"{mix:.1f}"
    print(f"SLEM = {slem:.4f}, mixing time (1 %) = {mix_txt} steps of "
          f"{model.lag_revolutions:g} rev")
    print(_regime_line(model))
    if args.plots is not None:
        written = _plots(model, args.plots, U[:, 0])
        print("plots: " + ", ".join(str(p) for p in written))
    return 0


def _regime_line(model) -> str:
    """The regime the bed showed in the identification data, with the measures behind it."""
    if model.regime is None:
        return "regime: unknown (no velocities: identify from a run made with --velocities)"
    m = model.meta
    return (f"regime: {model.regime} (observed in the bed: co-rotating share "
            f"{m['co_rotating']:.2f}, free flight {m['free_flight']:.3f}, surface "
            f"{m['surface_curvature']:.2f} diameters off a line; thresholds in "
            "drumctl.kinematics.THRESHOLDS)")


_PLOT_NAMES = ("u1.png", "eigenvalues.png", "transition_matrix.png")


def _plots(model, folder: Path, u1) -> list[Path]:
    from drumctl import plots

    rpm = "" if model.rpm is None else f" at {model.rpm:g} rpm"
    figures = []
    if model.grid is not None:
        figures.append((_PLOT_NAMES[0],
                        lambda ax: plots.cell_map(model.grid, u1, ax, title=f"u1{rpm}")))
    figures.append((_PLOT_NAMES[1], lambda ax: plots.eigenvalues(
        model.P, ax, annotate=3, title=f"eigenvalues of P{rpm}")))
    figures.append((_PLOT_NAMES[2], lambda ax: plots.transition_matrix(
        model.P, ax, title=f"P[to, from]{rpm}")))
    out = []
    for name, draw in figures:
        fig, ax = plots.new_figure()
        draw(ax)
        out.append(plots.save(fig, folder / name, dpi=120, tight=False, bbox_inches="tight"))
    return out
