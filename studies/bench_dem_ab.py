"""The DEM step of this tree against an earlier revision, timed in one process.

Usage::

    python -m studies.bench_dem_ab --baseline REV [--axial periodic|walls] [--tile 1]
                                   [--threads 1] [--steps 2000] [--repeat 9]

The shared test machine's speed drifts by up to 1.5x within an hour, so two benchmark runs in
separate processes cannot resolve a 10 % change. This study exports the baseline's ``drumctl``
package (``git archive REV``) under another name (``drumctl_base``), imports it beside the
working tree's, starts both from one flowing bed (the paper drum settled and turned for one
revolution at its rpm; ``--tile K`` makes a periodic slice K times as long), and times
``--steps`` steps of each in turn, ``--repeat`` times. It prints the speed of both and the
median of the paired ratios (this tree over the baseline).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

from drumctl.testing import flowing_bed, tiled_bed

ROOT = Path(__file__).resolve().parents[1]


def export_baseline(rev: str, into: Path) -> None:
    """``drumctl`` at ``rev`` as the package ``drumctl_base`` under ``into``."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "drumctl"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    pkg = into / "drumctl_base"
    (into / "drumctl").rename(pkg)
    for path in pkg.rglob("*.py"):
        text = path.read_text()
        text = re.sub(r"\b(from|import) drumctl\b", r"\1 drumctl_base", text)
        path.write_text(text.replace('"drumctl.dem.', '"drumctl_base.dem.'))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare against")
    ap.add_argument("--axial", choices=("periodic", "walls"), default="periodic")
    ap.add_argument("--tile", type=int, default=1,
                    help="periodic slice this many times as long (periodic only)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args(argv)
    if args.tile < 1 or (args.tile > 1 and args.axial != "periodic"):
        ap.error(f"--tile {args.tile}: a positive integer, and 1 with end walls")

    from drumctl.dem import Bed
    from drumctl.dem.engine import State
    from drumctl.scene import Scene

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        export_baseline(args.baseline, tmp)
        sys.path.insert(0, str(tmp))
        import drumctl_base.dem as base_dem
        import drumctl_base.dem.engine as base_engine
        from drumctl_base.scene import Scene as BaseScene

        scene = Scene.paper().updated(drum={"axial": args.axial})
        dt, w = scene.time_step, scene.run.omega
        bed_file = tmp / "flowing_bed.h5"
        flowing_bed(scene, 1.0).write(bed_file)

        k, steps = args.tile, max(200, args.steps // args.tile)
        runs = {}
        for name, scene_cls, bed_cls, state_cls in (
                ("baseline", BaseScene, base_dem.Bed, base_engine.State),
                ("this tree", Scene, Bed, State)):
            sc = scene_cls.paper().updated(drum={"axial": args.axial})
            bed = bed_cls.read(bed_file)
            if name == "this tree":  # start in particle order, as the baseline does
                bed = dataclasses.replace(bed, storage_order=None, steps_since_sort=0)
            big = sc.updated(drum={"length": sc.drum.length * k},
                             particles={"count": sc.particles.count * k})
            st = state_cls(big, tiled_bed(bed, sc, k, bed_cls), threads=args.threads)
            st.advance(100, dt, 0.0, w, 0.0)
            runs[name] = st
        times = {name: [] for name in runs}
        for _ in range(args.repeat):
            for name, st in runs.items():
                t = time.perf_counter()
                st.advance(steps, dt, 0.0, w, 0.0)
                times[name].append(time.perf_counter() - t)
    n = runs["this tree"].n
    for name, v in times.items():
        print(f"{name:>10}: {n * steps / min(v) / 1e6:6.2f} M particle-steps/s best, "
              f"{n * steps / statistics.median(v) / 1e6:6.2f} median")
    ratios = [b / a for b, a in zip(times["baseline"], times["this tree"])]
    print(f"{n} particles, {args.axial}, {args.threads} thread(s), {args.repeat} x {steps} "
          f"steps: this tree / baseline = {statistics.median(ratios):.3f} (paired median; "
          f"range {min(ratios):.3f}-{max(ratios):.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
