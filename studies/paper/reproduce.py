"""Reproduce the paper's Fig. 3 (CDI against rpm), Fig. 4 (u1 at 40/150/210/230 rpm) and its
regime table on the paper drum (end walls), with the regime observed in the bed at every speed.

    python -m studies.paper.reproduce --out studies/out/paper     # 15 speeds, 2 + 20 revolutions
    python -m studies.paper.reproduce --out DIR --revolutions 5 --warmup 1   # a quick look

Each speed warms up for ``--warmup`` revolutions and then, one revolution at a time, for up to
``--settle`` more until the share of the bed turning with the wall has settled (as the
quickstart does): at the centrifuging speeds the bed locks onto the wall over the first few
revolutions, and a learning window that starts before it has locked puts that transient into P
and the CDI.

Writes into --out: cdi_vs_rpm.png (Fig. 3), u1_paper_speeds.png (Fig. 4), regimes.md (the
observed regimes beside the paper's table, the onset of centrifuging and its Froude number),
results.json, and the sweep folder (resumable).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from drumctl import analysis, plots
from drumctl.plots import sweep_cdi
from drumctl.quickstart import QUICK_SETTLE
from drumctl.regimes import froude, paper_regime
from drumctl.scene import Scene
from drumctl.signals import stop_on_signals
from drumctl.store import atomic_write_text
from drumctl.sweep import parse_rpm_list, run_sweep

SPEEDS = (10.0, 40.0, 70.0, 100.0, 120.0, 150.0, 180.0, 190.0, 200.0, 210.0, 220.0, 230.0,
          260.0, 290.0, 320.0)
"""The paper's 12 speeds plus 190, 200 and 220 rpm, which resolve the collapse of the CDI."""
FIG4_SPEEDS = (40.0, 150.0, 210.0, 230.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("studies/out/paper"))
    ap.add_argument("--revolutions", type=int, default=20,
                    help="learning revolutions per speed (default: 20)")
    ap.add_argument("--warmup", type=int, default=2, help="warm-up revolutions per speed "
                    "(default: 2)")
    ap.add_argument("--settle", type=int, default=QUICK_SETTLE, metavar="N",
                    help="warm-up revolutions a speed may add, one at a time, until the share "
                         f"of the bed turning with the wall has settled (default {QUICK_SETTLE}, "
                         "as the quickstart; 0: "
                         "the fixed warm-up)")
    ap.add_argument("--rpm-list", help="speeds (default: 15 speeds from 10 to 320 rpm)")
    ap.add_argument("--workers", type=int)
    ap.add_argument("--scene", type=Path, help="another drum (default: the paper's)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)

    speeds = parse_rpm_list(args.rpm_list) if args.rpm_list else list(SPEEDS)
    speeds = sorted(set(speeds) | set(FIG4_SPEEDS))
    base = Scene.paper() if args.scene is None else Scene.from_toml(args.scene)
    scene = base.updated(run={"revolutions": args.revolutions,
                              "warmup_revolutions": args.warmup})
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # no step changes: the study needs P and the CDI per speed, not the surrogate
    sweep = run_sweep(scene, speeds, out / "sweep", workers=args.workers, step_revolutions=0,
                      settle_revolutions=args.settle, progress=not args.no_progress)
    t_sweep = time.perf_counter() - t0
    print(sweep.table())
    sweep_cdi(sweep, out / "cdi_vs_rpm.png")

    rows = []
    models = {m.rpm: m for m in sweep.models()}
    for job in sweep.finished:
        m = models[job.rpm]
        sigma = analysis.spatial_modes(m.P)[0]
        u1 = analysis.spatial_modes(m.P)[1][:, 0]
        rows.append({"rpm": job.rpm, "froude": float(froude(job.rpm, scene.drum.radius)),
                     "paper": paper_regime(job.rpm), "observed": m.regime or "unknown",
                     **job.summary, "sigma1": float(sigma[0]),
                     "u1_max_abs": float(np.max(np.abs(u1))),
                     "free_flight": float(m.meta.get("free_flight", np.nan)),
                     "angle_of_repose": float(m.meta.get("angle_of_repose", np.nan)),
                     "surface_curvature": float(m.meta.get("surface_curvature", np.nan)),
                     "co_rotating_per_revolution": np.asarray(
                         m.meta.get("co_rotating_per_revolution", [])).tolist(),
                     "wall_time": job.wall_time})
    _fig4(models, out / "u1_paper_speeds.png")
    t_total = time.perf_counter() - t0
    table = _regime_table(rows)
    resumed = sum(j.status == "skipped" for j in sweep.finished)
    onset = next((r for r in rows if r["observed"] == "centrifuging"), None)
    peak = max(rows, key=lambda r: r["cdi"]) if rows else None
    onset_text = ("No speed centrifuged." if onset is None else
                  f"The bed centrifuges from {onset['rpm']:g} rpm (Froude number "
                  f"{onset['froude']:.2f}; the paper's table: 230 rpm, Froude "
                  f"{float(froude(230.0, scene.drum.radius)):.2f}). The CDI peaks at "
                  f"{peak['cdi']:.2f} ({peak['rpm']:g} rpm, {peak['observed']}); at the "
                  f"centrifuging speeds it is "
                  + ", ".join(f"{r['cdi']:.2f}" for r in rows if r["observed"] == "centrifuging")
                  + ".")
    settle = f" (+ up to {args.settle} until settled)" if args.settle else ""
    text = (f"# Paper reproduction: {len(rows)} speeds, {args.warmup} warm-up{settle} + "
            f"{args.revolutions} learning revolutions each\n\n"
            f"The paper drum ({scene.drum.diameter * 1000:g} mm x "
            f"{scene.drum.length * 1000:g} mm, axial = {scene.drum.axial!r}), "
            f"{scene.particles.count} particles, dt = {scene.time_step:.3g} s "
            f"({scene.time_step_fraction:.2f} of the Rayleigh step). {onset_text}\n\n"
            f"Wall time of this invocation: sweep {t_sweep:.0f} s, total {t_total:.0f} s"
            f" ({resumed} of {len(rows)} speeds resumed from an earlier run). Job wall "
            f"times (the DEM and the identification; a job whose DEM segments were already on "
            f"disk only identifies), summed over speeds: "
            f"{sum(r['wall_time'] for r in rows):.0f} s (longest "
            f"{max(r['wall_time'] for r in rows):.0f} s at {_slowest(rows):g} rpm).\n\n"
            f"{table}\n")
    atomic_write_text(out / "regimes.md", text)
    atomic_write_text(out / "results.json", json.dumps(
        {"speeds": rows, "wall_time_sweep": t_sweep, "wall_time_total": t_total,
         "revolutions": args.revolutions, "warmup": args.warmup,
         "scene": scene.to_dict(), "centrifuging_from_rpm": None if onset is None else
         onset["rpm"],
         "failed": [{"rpm": j.rpm, "error": j.error} for j in sweep.failed]}, indent=1))
    print(text)
    return 0 if not sweep.failed else 1


def _fig4(models, path):
    picks = [models[r] for r in FIG4_SPEEDS if r in models]
    fig, axes = plots.new_figure(1, len(picks), figsize=(3.6 * len(picks), 3.6), squeeze=False)
    for k, (ax, m) in enumerate(zip(axes.flat, picks)):
        u1 = analysis.spatial_modes(m.P)[1][:, 0]
        plots.cell_map(m.grid, u1, ax=ax, legend=(k == len(picks) - 1),
                       title=f"{m.rpm:g} rpm ({m.regime or 'unknown'}; paper: "
                             f"{paper_regime(m.rpm)})")
    plots.save(fig, path, dpi=100)


def _regime_table(rows) -> str:
    head = ("| rpm | Froude | paper | observed | CDI [95 %] | eq. 19 | "
            "sigma1 | max abs u1 | co-rotating | free flight | angle of repose (deg) |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        lines.append(
            f"| {r['rpm']:g} | {r['froude']:.2f} | {r['paper']} | {r['observed']} | "
            f"{r['cdi']:.2f} [{r['cdi_low']:.2f}, {r['cdi_high']:.2f}] | {r['cdi_raw']:.2f} | "
            f"{r['sigma1']:.3f} | "
            f"{r['u1_max_abs']:.3f} | {r['co_rotating']:.2f} | {r['free_flight']:.3f} | "
            f"{_num(r['angle_of_repose'])} |")
    return "\n".join(lines)


def _slowest(rows) -> float:
    return max(rows, key=lambda r: r["wall_time"])["rpm"]


def _num(v) -> str:
    return "-" if not np.isfinite(v) else f"{v:.1f}"


if __name__ == "__main__":
    try:
        with stop_on_signals():  # SIGTERM/SIGHUP stop as Ctrl-C does; re-running resumes
            status = main()
    except KeyboardInterrupt as exc:
        print(f"reproduce.py: stopped ({getattr(exc, 'name', 'SIGINT')}); finished speeds are "
              "kept and resume on the next run", file=sys.stderr)
        status = getattr(exc, "exit_status", 130)
    sys.exit(status)
