"""numba's disk cache must never hand one feature set the machine code of another.

numba numbers the entries of a cache index file without a lock. Closures of one factory share an
index file unless their qualified names differ, so two processes compiling the periodic and the
end-wall kernels at the same time could both write entry n, and a drum with end walls would then
run the periodic kernels (it happened: particles left the drum through its end walls).
"""

import os
import subprocess
import sys

import pytest

from drumctl.dem.contact import make_force_kernels
from drumctl.dem.integrate import make_stepper

FEATURE_SETS = [(rolling, periodic) for rolling in (True, False) for periodic in (True, False)]


def _cached_kernels(ns):
    return {name: disp for name, disp in vars(ns).items()
            if getattr(disp, "_cache", None) is not None and hasattr(disp._cache, "_impl")}


@pytest.mark.parametrize("factory", ["force", "stepper"])
def test_every_feature_set_has_its_own_cache_files(factory):
    paths = {}
    for rolling, periodic in FEATURE_SETS:
        for parallel in ((False, True) if factory == "stepper" else (False,)):
            ns = (make_stepper(rolling, periodic, parallel) if factory == "stepper"
                  else make_force_kernels(rolling, periodic))
            kernels = _cached_kernels(ns)
            assert kernels, "no disk-cached kernels found"
            for name, disp in kernels.items():
                base = disp._cache._impl._filename_base
                assert base not in paths, f"{name} of {(rolling, periodic, parallel)} shares " \
                                          f"the cache file {base} with {paths.get(base)}"
                paths[base] = (rolling, periodic, parallel, name)


_SETTLE = """
import numpy as np
from drumctl.dem import settle
from drumctl.dem.integrate import make_stepper
from drumctl.scene import Scene
for axial in {order!r}:
    scene = Scene.paper().updated(drum={{"diameter": 0.04, "length": 0.012, "axial": axial}},
                                  particles={{"count": 100}})
    bed = settle(scene, progress=False)
    z, r = bed.positions[:, 2], bed.radii
    if axial == "walls":
        assert np.all(z >= 0.9 * r) and np.all(z <= scene.drum.length - 0.9 * r), "left the drum"
    if {warm!r}:  # everything came from the disk cache: this process compiled nothing
        stats = make_stepper(True, axial == "periodic", False).advance.stats
        assert stats.cache_hits and not stats.cache_misses, f"{{axial}}: compiled again"
"""


def test_compiling_two_feature_sets_at_once_keeps_them_apart_and_cached(tmp_path):
    # The race itself (about 25 s; before the fix it failed on this machine): two processes
    # fill an empty cache at the same time, one with the periodic kernels and one with the
    # end-wall ones; a third then loads both in one process, from the cache only.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    procs = [subprocess.Popen([sys.executable, "-c", _SETTLE.format(order=[axial], warm=False)],
                              env=env) for axial in ("periodic", "walls")]
    for p in procs:
        p.wait(timeout=600)
    res = subprocess.run([sys.executable, "-c",
                          _SETTLE.format(order=["periodic", "walls"], warm=True)],
                         env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
