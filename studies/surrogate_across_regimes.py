"""Study: the surrogate of the standard pipeline across regime changes, against held-out DEM runs.

    python -m studies.surrogate_across_regimes --out docs/surrogate --sweep SWEEP_DIR

1. **Training, the standard pipeline**: ``drumctl.sweep.run_sweep`` of the paper drum (end walls)
   at 40, 70, 100, 150, 210 and 260 rpm (rolling, cataracting, centrifuging), 2 warm-up + 20
   learning revolutions, with its default step runs (the steady bed of every speed stepped to
   every other speed, 4 revolutions each) and chained steps (from the beds of the step runs
   that had not settled after one revolution, after it, and of those that never settle, after
   each revolution, stepped on to the other speeds: a ring forming, a ring stepped down to 150
   rpm). A finished sweep folder of the same scene is reused
   (``--sweep``; the paper study's folder holds the steady jobs).
2. **Eight surrogates from that folder**, all with the start-up operator: *steady* (steady
   operators only), *pooled* (the step runs pooled by the speed of the revolution each
   transition starts in and added to the steady counts: ``surrogate build --transient``),
   *neighbours* (step responses of the steps between neighbouring speeds only, each step from
   the steady bed of the speed before it: the surrogate of ``sweep --steps neighbours`` with
   ``step_memory=False`` and no blend), *nearest* (the step responses of every pair, with the
   memory of ``drumctl.step_response``, every speed standing for its nearest identified one:
   ``step_blend=False``), *steps* (the same with the blend between step targets: the path
   rule, ``step_rule="path"``), *nearest-bed* (the same records chosen by the bed instead of
   the path, ``step_rule="nearest-bed"``, one record per revolution, ``bed_records=1``) and
   *two-records* (the nearest-bed rule blending the two records whose beds are nearest,
   ``bed_records=2``: the default of a surrogate that ``surrogate build SWEEP_DIR`` makes of a
   default sweep, with the start-ups between identified speeds and their later revolutions
   interpolated while a schedule from rest holds its first speed) and *identified-startups*
   (the same with the start-ups at the identified speeds only and every start-up revolution
   after the first a record of the nearest-bed rule: the default before).
3. **Held-out DEM runs**: other seeds than the sweep's (the bed settled anew), schedules not in
   training: one that crosses cataracting -> centrifuging -> cataracting (two seeds: their
   difference is the DEM's own noise), the same with 0.25 s speed ramps (a 210 rpm revolution
   lasts 0.29 s, and a ramp must end within its revolution), a longer one from rolling through
   centrifuging and back whose steps were not all recorded (stand-ins), one that never
   centrifuges, and one from a running bed (150 rpm) into centrifuging and out of it. The
   rule of ``drumctl.step_response`` was chosen on these and on two more sets of four, each
   run after the previous choice: set 2 (other seeds and schedules, 0.2 s ramps, a bed running
   at 40 rpm) showed that a memory of a fixed number of revolutions misleads the surrogate
   (memory until the recorded bed has settled replaced it); set 3 (speeds between the
   identified ones, 0.25 s ramps, a bed running at 100 rpm) showed that the first revolution
   after a step needs the transitions from the moment of the step, not those that start later
   in it. The last set of four (*held out*: other seeds again, another ramp, speeds not
   identified, a bed running at 150 rpm) was run after the last choice; its figures are the
   held-out result for those rules. The blend between step targets was chosen afterwards on
   set 3's speeds between the identified ones and tried on the *blend set* (two schedules at
   speeds no step went to); the *held out 2* set (four more seeds and schedules between
   identified speeds, through the ring threshold and from a running bed) was run after the
   blend was fixed in the package. The *held out 3* set (four more seeds and schedules through
   the band of speeds where the bed locks onto the wall, 160-200 rpm) was run after three
   variants had been tried on the earlier sets and not adopted (a state that also says which
   particles move with the wall, a seventh identified speed at 180 rpm, two other memory
   rules); it measures the package's rule. The chained steps were added after a DEM floor per
   case showed that the surrogate's worst revolutions at identified speeds were those of a
   ring brought down to 150 rpm and then further; the *held out 4* set (seeds 51-54, four
   schedules with such paths, at identified speeds and between them, with ramps and from a
   running ring) was chosen before the chained surrogate was run on it. It showed a ring two
   revolutions old read as the bed it came from, because its recorded bed was just outside
   the tolerance that counts as settled; the tolerance was raised from 0.05 to 0.07 (above a
   ring's own revolution-to-revolution spread), and the *held out 5* set (seeds 61-64, rings
   stepped down while still forming or young) was run after that. It showed such a ring read
   as the slow bed it came from; the memory now holds only while the recorded bed is no nearer
   the new speed's steady bed than the old one's (where no chained step recorded the path), and
   the *held out 6* set (seeds 71-74) was run after that. It showed rings one or two
   revolutions old, still nearer the bed they came from, stepped down as that bed; the sweep
   then recorded chained steps from every step that had not settled after one revolution,
   after each revolution before it settled, and the *held out 7* set (seeds 81-84) was chosen
   before that surrogate was run on it. It showed a ring that had formed, brought down by a
   chained step and then further, read as the slow bed the chain started from; the bed now
   steps on as the bed the nearer-bed rule reads it as, and the *held out 8* set (seeds 91-94)
   was chosen before that rule was run on it. It showed chained steps through 230 rpm read as
   the path through 210, where a ring forms more slowly. A blend of the paths through the
   identified speeds on either side of such a speed was tried, and the *held out 9* set (seeds
   96-99) was chosen before it was run on it; it did worse there than the rule without it, and
   was not adopted. Over all nine sets, the chains after the second revolution of a ring that
   goes on to settle were the ones that did harm between identified speeds (a ring two
   revolutions into forming is mostly a ring, which the nearer-bed rule reads it as); the sweep
   now records chains after the first revolution only, except for steps that never settle, and
   the *held out 10* set (seeds 201-204) was chosen before that rule was run on it. The replica
   oracle (6.) then showed that a chain knowing each schedule's own transitions meets the goals
   nearly everywhere, and that the surrogate loses most between identified speeds and on paths
   its rules do not read as recorded. The nearest-bed rule (``drumctl.step_response``) chooses
   the recorded revolution by the bed instead of the path; the *held out 11* set (seeds
   211-214) was chosen before it was run on it, and gave a mixed answer (better on average,
   worse in the worst revolution). The *held out 12* set (seeds 221-224) was chosen before
   either rule was run on it, with the decision stated in advance: over sets 11 and 12
   together, the nearest-bed rule would become the default if its mean were lower and its
   count of revolutions above 0.10 no higher. It was, and it is. The *held out 13* set (seeds
   231-234) was chosen after that decision, before the default was run on it: it measures the
   default, and decides nothing. The sweep then recorded the start-up out of the settled bed
   for as many revolutions as a step run, and the nearest-bed rule took the revolutions after
   the first in which the bed had not settled as records (its worst revolutions were the
   second and third after a start at 150-160 rpm, a bed no record started from). The *held
   out 14* set (seeds 241-244, starts from rest at and above 140 rpm and one at rolling) was
   chosen before that was run on it, with the decision stated in advance: the start-up records
   stay in the default if, over set 14, the mean and the count of revolutions above 0.10 with
   them are no higher than without. Before set 14's results were seen, a blend of the two
   records whose beds are nearest the predicted bed (weights inverse to their distances) was
   tried on the first 68 cases, and the *held out 15* set (seeds 251-254, two from running
   beds, two between identified speeds) was chosen before it was run on it, with the decision
   stated in advance: the blend becomes the default if, over sets 14 and 15 together, its mean
   is lower and its count of revolutions above 0.10 no higher than the rule with one record.
   Both held: with the start-up records set 14 was 0.085 on average with 8 revolutions above
   0.10, without them 0.088 and 12; over sets 14 and 15 the blend was 0.072 and 7, one record
   0.076 and 12. The worst revolutions were then those of starts from rest at speeds between the
   identified ones (140-160 rpm), whose start-up no record was like. The sweep now records
   start-ups between neighbouring speeds whose start-ups differ (``refine_startups``: here at
   112.5, 125, 137.5, 165, 180, 195, 222.5, 235 and 247.5 rpm), and while a schedule from rest
   holds its first speed each start-up revolution is interpolated between the start-ups around
   that speed (``startup_revolutions``). A seventh identified speed at 180 rpm (steady job,
   steps and 106 of its 125 chained steps) was tried on the first 76 cases before and changed
   nothing (0.058, 45 revolutions above 0.10). The *held out 16* set (seeds 261-264, four starts
   from rest at 125-190 rpm) was chosen before either was run on it, with the decision stated in
   advance: the refined start-ups and their interpolated revolutions stay in the default if,
   over set 16, the mean and the count of revolutions above 0.10 with them are no higher than
   with start-ups at the identified speeds only and the rule before (*identified-startups*).
   They were: 0.066 and 2 revolutions with them, 0.099 and 15 without.
4. **python-control at and between centrifuging speeds**: the deviation model of the
   surrogate at 150-260 rpm (``drumctl.linear.statespace``), its spectral radius, and balanced
   truncation to 5, 10 and 20 states against the H-infinity bound.
5. **Per revolution**: the total-variation (TV) distance of the surrogate's whole-bed
   distribution over the 88 cells from the DEM's, and of a tagged subset's (the particles in the
   left half of the drum at the start). **The DEM floor of every case**: each schedule is also
   run from a bed of another seed (its *replica*, seed + 100, settled anew), and the floor of a
   revolution is the TV between the two runs divided by sqrt(2): the distance of one run from
   the mean of runs, for independent noise. No predictor of the mean of runs can be expected to
   come nearer one run than that. The floor differs from case to case (a bed locking onto the
   wall or a ring collapsing is less repeatable than a bed cascading), which is why every case
   has its own.
6. **The replica oracle of every case**: a chain of one operator per revolution, counted from
   the case's replica run itself (one start per particle at the beginning of each revolution),
   applied to the case's own start. It is a Markov chain on the same cells that knows the
   schedule's own transitions, from one other realization of the size of one recorded step
   run. Its distance from the run is what the cell state and one realization of training
   allow; the surrogate's distance beyond it is what the surrogate loses by having records
   only at its identified speeds and recorded paths.

Every DEM run is cached by its content (``--cache``; ``drumctl.runcache``); the DEM runs of the
cases are spread over ``--workers`` processes. The per-revolution distributions of every DEM run
(the case and its replica, whole bed ``S`` and tagged subset ``T``) are kept in
``OUT/dem_distributions.npz`` (``case<i>_<run|replica>_<S|T>``, ``i`` in the order of ``CASES``),
so that other measures against the DEM need no DEM run.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drumctl import dem, markov
from drumctl.analysis import propagate_schedule
from drumctl.cells import CellGrid
from drumctl.runcache import RunCache
from drumctl.scene import Scene
from drumctl.stochastic import counts_to_P, tv_distance
from drumctl.store import atomic_path, atomic_write_text
from drumctl.surrogate import SpeedScheduledModel
from drumctl.sweep import run_sweep, sweep_files
from drumctl.trajectory import Trajectory
from drumctl.units import parse_schedule

SPEEDS = (40.0, 70.0, 100.0, 150.0, 210.0, 260.0)
CROSS = "100x3,150x3,210x5,150x3,100x2"
CASES = (  # name, schedule, seed, ramp time (s), speed of a running bed before it (or None)
    ("cross", CROSS, 7, 0.0, None),
    ("cross, other seed", CROSS, 8, 0.0, None),
    ("cross, 0.25 s ramps", CROSS, 7, 0.25, None),
    ("rolling to centrifuging and back", "40x2,70x2,150x3,210x4,260x2,150x3,70x2", 9, 0.0, None),
    ("never centrifuges", "40x2,100x3,150x4,70x3", 7, 0.0, None),
    ("from a running bed", "210x4,100x3", 9, 0.0, 150.0),
    ("set 2: rolling, centrifuging, down, up, down", "40x2,150x2,260x4,100x3,210x3,70x2", 11,
     0.0, None),
    ("set 2: 0.2 s ramps", "70x3,210x4,150x2,40x3", 12, 0.2, None),
    ("set 2: never centrifuges", "100x2,150x3,100x2,150x2,40x2", 13, 0.0, None),
    ("set 2: from a running bed", "260x3,150x4", 14, 0.0, 40.0),
    ("set 3: ring to rolling and up again", "70x2,260x3,40x2,210x4,100x3", 15, 0.0, None),
    ("set 3: speeds between the identified ones", "150x3,230x4,180x3,120x3", 16, 0.0, None),
    ("set 3: 0.25 s ramps", "40x3,100x2,210x5,40x3", 17, 0.25, None),
    ("set 3: from a running bed", "260x4,70x3", 18, 0.0, 100.0),
    ("held out: rolling to the ring and down to cataracting", "40x3,260x3,150x3,70x2", 19,
     0.0, None),
    ("held out: up and down through the ring", "100x2,210x3,40x2,260x3,100x2", 20, 0.0, None),
    ("held out: 0.2 s ramps between speeds not identified", "60x2,140x3,240x3,90x3", 21, 0.2,
     None),
    ("held out: from a running bed, down to rolling", "210x3,40x3", 22, 0.0, 150.0),
    ("blend set: speeds not stepped to", "80x2,170x3,250x3,130x3", 31, 0.0, None),
    ("blend set: 0.2 s ramps, speeds not stepped to", "50x2,190x3,240x2,120x3", 32, 0.2, None),
    ("held out 2: 0.2 s ramps into a ring between identified speeds", "90x2,200x3,245x3,110x3",
     33, 0.2, None),
    ("held out 2: a ring down to just above where it locks", "160x3,235x3,175x3,60x2", 34,
     0.0, None),
    ("held out 2: from a running bed, between identified speeds", "185x3,125x3", 35, 0.0,
     100.0),
    ("held out 2: never centrifuges, between identified speeds", "55x2,120x3,85x3", 36, 0.0,
     None),
    ("held out 3: rolling up through the band into the ring and back down",
     "70x2,170x3,250x3,130x3", 41, 0.0, None),
    ("held out 3: a ring brought down in two stages, 0.2 s ramps", "100x2,240x3,190x2,80x3",
     42, 0.2, None),
    ("held out 3: from a ring running at 210, down into the band and up", "165x3,225x3,50x2",
     43, 0.0, 210.0),
    ("held out 3: cataracting to the edge of the band and back", "110x2,165x4,95x3", 44, 0.0,
     None),
    ("held out 4: a ring down to cataracting for two revolutions, then rolling",
     "40x2,210x3,150x2,70x3", 51, 0.0, None),
    ("held out 4: a ring down for one revolution, then rolling, 0.2 s ramps",
     "100x2,260x2,150x1,40x3", 52, 0.2, None),
    ("held out 4: chains between speeds not identified", "70x2,230x3,140x3,90x2,200x3", 53,
     0.0, None),
    ("held out 4: from a running ring, down, up again and down", "150x3,260x2,150x2,100x3", 54,
     0.0, 260.0),
    ("held out 5: a ring still forming stepped down", "70x2,210x2,100x3", 61, 0.0, None),
    ("held out 5: a ring two revolutions old stepped down, 0.2 s ramps", "40x2,260x2,70x3", 62,
     0.2, None),
    ("held out 5: a young ring down to cataracting, then rolling", "100x3,260x2,150x2,40x2", 63,
     0.0, None),
    ("held out 5: from cataracting into the ring and down", "150x2,260x2,100x3", 64, 0.0, None),
    ("held out 6: a ring one revolution old stepped down to rolling", "40x3,210x1,70x3", 71,
     0.0, None),
    ("held out 6: a young ring down to cataracting, 0.2 s ramps", "100x2,260x1,150x3", 72, 0.2,
     None),
    ("held out 6: a ring two revolutions old stepped down to rolling", "70x2,210x2,40x3", 73,
     0.0, None),
    ("held out 6: into the ring between identified speeds and down", "150x2,240x2,90x3", 74,
     0.0, None),
    ("held out 7: a ring one revolution old from rolling down to cataracting",
     "40x2,260x1,100x3", 81, 0.0, None),
    ("held out 7: a young ring down in two stages, 0.2 s ramps", "70x3,210x2,150x2,40x2", 82,
     0.2, None),
    ("held out 7: a ring one revolution old down to rolling, 0.25 s ramps", "100x2,210x1,40x3",
     83, 0.25, None),
    ("held out 7: from a running bed into the ring between identified speeds and down",
     "230x2,120x3", 84, 0.0, 60.0),
    ("held out 8: into a young ring between identified speeds and down between them",
     "60x2,230x2,130x3", 91, 0.0, None),
    ("held out 8: a ring one revolution old down into the band, then rolling, 0.2 s ramps",
     "100x2,250x1,170x3,70x2", 92, 0.2, None),
    ("held out 8: a young ring down between identified speeds and up again",
     "40x3,200x2,120x2,240x2", 93, 0.0, None),
    ("held out 8: from a running bed into the band and down", "190x2,80x3", 94, 0.0, 90.0),
    ("held out 9: rolling into a young ring between identified speeds, down to cataracting",
     "50x2,240x2,110x3", 96, 0.0, None),
    ("held out 9: a young ring down into the band and to rolling, 0.2 s ramps",
     "100x3,220x2,160x3,60x2", 97, 0.2, None),
    ("held out 9: one revolution in the band, down to cataracting", "70x2,190x1,120x3", 98, 0.0,
     None),
    ("held out 9: from a running bed into a young ring and down", "245x2,130x3", 99, 0.0, 40.0),
    ("held out 10: a ring two revolutions old between identified speeds, down to cataracting",
     "40x2,220x2,100x3", 201, 0.0, None),
    ("held out 10: a ring two revolutions old down to the ring threshold", "100x2,260x2,150x3",
     202, 0.0, None),
    ("held out 10: into a young ring and down between identified speeds, 0.2 s ramps",
     "40x2,250x2,140x3", 203, 0.2, None),
    ("held out 10: from a running bed into the band and down", "200x2,90x3", 204, 0.0, 50.0),
    ("held out 11: from rest up through the band into the ring, down to rolling",
     "60x2,180x3,255x3,45x3", 211, 0.0, None),
    ("held out 11: a young ring down between identified speeds and up again, 0.2 s ramps",
     "90x2,235x2,135x2,215x3", 212, 0.2, None),
    ("held out 11: from a running bed into a young ring, down to cataracting", "250x2,110x3",
     213, 0.0, 120.0),
    ("held out 11: started at a cataracting speed, into the ring and down to rolling",
     "155x2,245x3,65x3", 214, 0.0, None),
    ("held out 12: rolling into the band for two revolutions and back to rolling",
     "50x2,175x2,60x3", 221, 0.0, None),
    ("held out 12: cataracting up into the ring and down in two stages, 0.25 s ramps",
     "120x2,250x3,160x2,80x2", 222, 0.25, None),
    ("held out 12: from a ring running at 240 rpm, down to cataracting and up again",
     "130x3,230x3", 223, 0.0, 240.0),
    ("held out 12: a ring one revolution old brought down to rolling", "80x2,240x1,45x3", 224,
     0.0, None),
    ("held out 13: rolling up to the edge of the band and back, 0.2 s ramps", "45x2,165x3,75x3",
     231, 0.2, None),
    ("held out 13: cataracting into the ring, down into the band and on to rolling",
     "110x2,255x3,185x2,55x3", 232, 0.0, None),
    ("held out 13: from a running bed into the ring and down between identified speeds",
     "225x3,145x3", 233, 0.0, 70.0),
    ("held out 13: a young ring brought down to cataracting and up again",
     "60x2,215x1,125x2,245x2", 234, 0.0, None),
    ("held out 14: started at a cataracting speed, into the ring and down to rolling",
     "160x3,250x2,90x3", 241, 0.0, None),
    ("held out 14: started at a ring-forming speed, down to cascading", "210x3,120x3", 242, 0.0,
     None),
    ("held out 14: started between cataracting speeds, up into the ring and down, 0.2 s ramps",
     "140x2,255x2,60x3", 243, 0.2, None),
    ("held out 14: started at rolling, up through the band and down", "50x2,200x3,100x3", 244,
     0.0, None),
    ("held out 15: from a bed running at 80 rpm into the ring and down to cataracting",
     "240x2,140x3", 251, 0.0, 80.0),
    ("held out 15: from a bed running at 180 rpm, down to rolling and up to cataracting",
     "60x3,160x3", 252, 0.0, 180.0),
    ("held out 15: rolling up into the band, down between identified speeds, 0.2 s ramps",
     "55x2,195x3,115x3", 253, 0.2, None),
    ("held out 15: cascading into a young ring, down to cataracting and up again",
     "90x2,230x1,130x2,200x2", 254, 0.0, None),
    ("held out 16: started in the band, into the ring and down to cascading",
     "165x3,245x2,110x3", 261, 0.0, None),
    ("held out 16: started between cataracting speeds, into the ring and down, 0.2 s ramps",
     "125x3,230x3,80x2", 262, 0.2, None),
    ("held out 16: started in the band near the ring, down and up into the ring",
     "190x2,140x3,255x2", 263, 0.0, None),
    ("held out 16: started in the band, down to cataracting and rolling, 0.25 s ramps",
     "175x4,100x2,45x2", 264, 0.25, None),
)
SETS = (  # summary key, prefix of the names of its cases, label in the table
    ("held_out", "held out:", "the held-out cases"), ("blend_set", "blend set:", "the blend set"),
    ("held_out_2", "held out 2:", "the second held-out set"),
    ("held_out_3", "held out 3:", "the third held-out set"),
    ("held_out_4", "held out 4:", "the fourth held-out set"),
    ("held_out_5", "held out 5:", "the fifth held-out set"),
    ("held_out_6", "held out 6:", "the sixth held-out set"),
    ("held_out_7", "held out 7:", "the seventh held-out set"),
    ("held_out_8", "held out 8:", "the eighth held-out set"),
    ("held_out_9", "held out 9:", "the ninth held-out set"),
    ("held_out_10", "held out 10:", "the tenth held-out set"),
    ("held_out_11", "held out 11:", "the eleventh held-out set"),
    ("held_out_12", "held out 12:", "the twelfth held-out set"),
    ("held_out_13", "held out 13:", "the thirteenth held-out set"),
    ("held_out_14", "held out 14:", "the fourteenth held-out set"),
    ("held_out_15", "held out 15:", "the fifteenth held-out set"),
    ("held_out_16", "held out 16:", "the sixteenth held-out set"),
)
RUNNING_REVOLUTIONS = 3  # revolutions at the running speed before the schedule starts
REPLICA_SEED = 100  # the replica of a case runs on its seed + this
MODELS = ("steady", "pooled", "neighbours", "nearest", "steps", "nearest-bed",
          "identified-startups", "two-records")


def _surrogates(folder: Path, speeds=SPEEDS) -> dict:
    """The surrogates of :data:`MODELS`, on the study's speeds only (a reused folder may hold
    more)."""
    speeds, folder = list(speeds), Path(folder)
    found = sweep_files(folder, speeds)
    plain = SpeedScheduledModel.from_models([markov.TransitionModel.read(p)
                                             for p in found.models])
    base = markov.with_startup_runs(plain, [Trajectory.read(p) for p in found.startup])
    runs = [Trajectory.read(p) for p, _ in found.steps]
    froms = [a for _, a in found.steps]
    extra, _ = markov.pool_transients(runs, base.grid, base.rpms, base.lag_revolutions)
    pooled = markov.with_transients(base, extra)
    chain_runs = [Trajectory.read(p) for p, _ in found.chains]
    chains = [c for _, c in found.chains]
    steps = markov.with_step_runs(base, runs, from_rpms=froms, chain_runs=chain_runs,
                                  chains=chains)
    identified = markov.with_startup_runs(steps, [Trajectory.read(folder / f"startup_{w:g}rpm.h5")
                                                  for w in speeds])
    near = [i for i, r in enumerate(runs)
            if abs(speeds.index(froms[i]) - speeds.index(float(r.rpm[0]))) == 1]
    neighbours = markov.with_step_runs(base, [runs[i] for i in near],
                                       from_rpms=[froms[i] for i in near])
    return {"steady": base, "pooled": pooled, "neighbours": neighbours, "nearest": steps,
            "steps": steps, "nearest-bed": steps, "identified-startups": identified,
            "two-records": steps}


def _revolution_counts(cells, n_cells: int, spr: int) -> np.ndarray:
    """Transition counts ``C[k, to, from]`` of revolution ``k``, one start per particle at its
    beginning (the transitions an oracle chain of the schedule is made of)."""
    n_rev = (cells.shape[0] - 1) // spr
    out = np.empty((n_rev, n_cells, n_cells), dtype=np.int64)
    for k in range(n_rev):
        start = np.zeros(cells.shape[0], dtype=bool)
        start[k * spr] = True
        out[k] = markov.count_transitions(cells, spr, mode="strided", start_mask=start,
                                          n_cells=n_cells)
    return out


def _dem_case(cache_dir, scene, grid, schedule, seed, ramp, running):
    """One DEM run of a case: its whole-bed and tagged distributions per revolution, its
    transition counts per revolution, and its cost.

    The bed is settled anew on ``seed`` and, for a case from a running bed, run at ``running``
    rpm first. The tagged subset is the particles in the left half of the drum at the start.
    """
    spr = scene.run.samples_per_revolution
    sc = scene.updated(run={"seed": seed})
    cache = RunCache(cache_dir, warmup_revolutions=0)
    bed = cache.settle(sc, label=f"xreg_seed{seed}")
    if running is not None:
        _, bed = dem.run(sc, bed=bed, rpm=running, revolutions=RUNNING_REVOLUTIONS,
                         warmup_revolutions=0, progress=False, return_bed=True)
    traj, cost = cache.run(sc, bed, label=f"xreg_seed{seed}", schedule=parse_schedule(schedule),
                           ramp_time=ramp)
    cells = grid.assign(traj.cross_section, drop_outside=True)
    tagged = np.flatnonzero(traj.cross_section[0, :, 0] < 0.0)
    return (markov.cell_distributions(cells, grid.n_cells, every=spr),
            markov.cell_distributions(cells, grid.n_cells, every=spr, particles=tagged),
            cost.wall_seconds, _revolution_counts(cells, grid.n_cells, spr))


def _dem_runs(cache_dir, scene, grid, workers: int) -> list:
    """The DEM runs of every case and of its replica, as ``[(run, replica), ...]``."""
    jobs = [(schedule, seed + extra, ramp, running)
            for _, schedule, seed, ramp, running in CASES for extra in (0, REPLICA_SEED)]
    ctx = multiprocessing.get_context("spawn")  # no forked numba state
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx) as pool:
        futures = [pool.submit(_dem_case, cache_dir, scene, grid, *job) for job in jobs]
        done = [f.result() for f in futures]
    return list(zip(done[0::2], done[1::2]))


def _case(models, name, schedule, seed, ramp, running, run, replica) -> dict:
    S_dem, T_dem, dem_seconds, _ = run
    S_rep, T_rep, _, counts_rep = replica
    s2 = math.sqrt(2.0)
    sched = parse_schedule(schedule)
    row = {"name": name, "schedule": schedule, "seed": seed, "ramp_time": ramp,
           "from_rpm": running, "dem_wall_seconds": dem_seconds,
           "replica_seed": seed + REPLICA_SEED,
           "floor_whole_bed_tv": (tv_distance(S_dem[1:], S_rep[1:], axis=1) / s2).tolist(),
           "floor_tagged_tv": (tv_distance(T_dem[1:], T_rep[1:], axis=1) / s2).tolist(),
           "whole_bed_tv": {}, "tagged_tv": {}, "surrogate_seconds": {}}
    for key, model in models.items():
        t = time.perf_counter()
        X = model.simulate(np.stack([S_dem[0], T_dem[0]], axis=1), sched,
                           from_rest=running is None, previous_rpm=running,
                           steps=key not in ("steady", "pooled"),
                           step_memory=key in ("nearest", "steps"), step_blend=key == "steps",
                           step_rule="nearest-bed" if key in ("nearest-bed", "two-records",
                                                              "identified-startups")
                           else "path", bed_records=1 if key == "nearest-bed" else 2,
                           startup_revolutions=key != "identified-startups")
        row["surrogate_seconds"][key] = time.perf_counter() - t
        row["whole_bed_tv"][key] = tv_distance(X[1:, :, 0], S_dem[1:], axis=1).tolist()
        row["tagged_tv"][key] = tv_distance(X[1:, :, 1], T_dem[1:], axis=1).tolist()
    # The oracle: the replica's own transitions, revolution by revolution.
    oracle = propagate_schedule(counts_to_P(counts_rep), np.arange(len(sched)),
                                np.stack([S_dem[0], T_dem[0]], axis=1))
    row["oracle_whole_bed_tv"] = tv_distance(oracle[1:, :, 0], S_dem[1:], axis=1).tolist()
    row["oracle_tagged_tv"] = tv_distance(oracle[1:, :, 1], T_dem[1:], axis=1).tolist()
    row["unrecorded_steps"] = [list(m) for m in
                               models["steps"].unrecorded_steps(sched, previous_rpm=running)]
    print(f"{name}: DEM {dem_seconds:.0f} s; floor mean {np.mean(row['floor_whole_bed_tv']):.3f}"
          f" max {np.max(row['floor_whole_bed_tv']):.3f}; oracle mean "
          f"{np.mean(row['oracle_whole_bed_tv']):.3f} max "
          f"{np.max(row['oracle_whole_bed_tv']):.3f}; "
          + ", ".join(f"{k} mean TV {np.mean(row['whole_bed_tv'][k]):.3f} max "
                      f"{np.max(row['whole_bed_tv'][k]):.3f}" for k in MODELS))
    return row


def _tvs(row, key: str, what: str) -> list:
    """A case's TV per revolution (``what``: whole_bed_tv or tagged_tv) of a model, of the
    oracle or of the DEM floor."""
    if key == "dem_floor":
        return row["floor_" + what]
    if key == "oracle":
        return row["oracle_" + what]
    return row[what][key]


def _linear(model) -> list[dict]:
    from drumctl import linear
    from drumctl.reduce import frequency_response, hinf_on_grid

    out = []
    for w in (150.0, 180.0, 210.0, 235.0, 260.0):
        full = linear.statespace(model, w, deviation=True)
        row = {"rpm": w, "states": int(full.A.shape[0]),
               "spectral_radius": float(np.abs(np.linalg.eigvals(full.A)).max()),
               "truncation": []}
        G = frequency_response(full.A, full.B, full.C, full.D)
        for r in (5, 10, 20):
            red = linear.reduced(model, w, r)
            ss = red.statespace()
            err = hinf_on_grid(G - frequency_response(ss.A, ss.B, ss.C, ss.D))
            row["truncation"].append({"states": r, "hinf_error": float(err),
                                      "bound": float(red.error_bound)})
        print(f"{w:g} rpm: spectral radius {row['spectral_radius']:.4f}; "
              + ", ".join(f"{t['states']} states {t['hinf_error']:.1e} (bound {t['bound']:.1e})"
                          for t in row["truncation"]))
        out.append(row)
    return out


def _plot(rows, path: Path) -> None:
    from drumctl import plots

    fig, axes = plots.new_figure(len(rows), 2, figsize=(11, 2.3 * len(rows)), sharey="col")
    colours = {"steady": "tab:grey", "pooled": "tab:orange", "neighbours": "tab:green",
               "nearest": "tab:purple", "steps": "tab:blue", "nearest-bed": "tab:brown",
               "identified-startups": "tab:pink", "two-records": "tab:olive"}
    for i, r in enumerate(rows):
        for j, what in enumerate(("whole_bed_tv", "tagged_tv")):
            ax = axes[i, j]
            for key in MODELS:
                v = r[what][key]
                ax.plot(np.arange(1, len(v) + 1), v, "o-", ms=3, color=colours[key],
                        label=key)
            f = r["floor_" + what]
            ax.plot(np.arange(1, len(f) + 1), f, "k:", label="DEM floor")
            ax.plot(np.arange(1, len(f) + 1), r["oracle_" + what], "k--", lw=0.8,
                    label="replica oracle")
            ax.axhline(0.10, color="tab:red", lw=0.8, ls="--")
            ax.set_title(f"{r['name']}: {r['schedule']}"
                         + (f" (from {r['from_rpm']:g} rpm)" if r["from_rpm"] else ""),
                         fontsize=8)
            ax.set_ylabel("whole-bed TV" if j == 0 else "tagged TV", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("revolution")
    axes[-1, 1].set_xlabel("revolution")
    plots.save(fig, path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--sweep", type=Path, default=None,
                   help="sweep folder (reused where it holds finished jobs of this scene; "
                        "default: OUT/sweep)")
    ap.add_argument("--cache", type=Path, default=Path("studies/out/dem_runs"))
    ap.add_argument("--revolutions", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--speeds", type=lambda v: tuple(float(x) for x in v.split(",")),
                    default=SPEEDS, metavar="R1,R2,...",
                    help="identified speeds of the sweep, rpm (default: %(default)s)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    folder = args.sweep or args.out / "sweep"
    scene = Scene.paper().updated(run={"revolutions": args.revolutions,
                                       "warmup_revolutions": args.warmup})
    t0 = time.perf_counter()
    sweep = run_sweep(scene, args.speeds, folder, workers=args.workers, progress=False)
    if sweep.failed:
        raise SystemExit(sweep.table())
    print(f"sweep ready in {time.perf_counter() - t0:.0f} s")
    models = _surrogates(folder, args.speeds)
    print(models["steps"])
    print(models["steps"].steps.describe())
    grid = CellGrid.paper(scene.drum.diameter)
    control_rows = _linear(models["steps"])
    t1 = time.perf_counter()
    runs = _dem_runs(args.cache, scene, grid, args.workers)
    print(f"DEM runs of {len(CASES)} cases and their replicas ready in "
          f"{time.perf_counter() - t1:.0f} s")
    rows = [_case(models, *case, *pair) for case, pair in zip(CASES, runs)]
    _plot(rows, args.out / "surrogate_across_regimes.png")
    arrays = {f"case{i}_{who}_{what}": pair[j][k] for i, pair in enumerate(runs)
              for j, who in enumerate(("run", "replica")) for k, what in enumerate("ST")}
    with atomic_path(args.out / "dem_distributions.npz") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)

    def _summary(subset):
        out = {}
        for key in MODELS + ("oracle", "dem_floor"):
            whole = [_tvs(r, key, "whole_bed_tv") for r in subset]
            out[key] = {"mean": float(np.mean([np.mean(v) for v in whole])),
                        "max": float(np.max([np.max(v) for v in whole])),
                        "revolutions_over_0.10": int(sum(np.sum(np.asarray(v) > 0.10)
                                                         for v in whole)),
                        "tagged_mean": float(np.mean([np.mean(_tvs(r, key, "tagged_tv"))
                                                      for r in subset]))}
        return out

    summary = _summary(rows)
    for key, prefix, _ in SETS:
        summary[key] = _summary([r for r in rows if r["name"].startswith(prefix)])
    identified = set(args.speeds)
    at_speeds = [set(parse_schedule(r["schedule"])) | ({r["from_rpm"]} if r["from_rpm"] else set())
                 <= identified for r in rows]
    parts = {"at_identified_speeds": [r for r, a in zip(rows, at_speeds) if a],
             "between_identified_speeds": [r for r, a in zip(rows, at_speeds) if not a]}
    summary.update({key: _summary(part) for key, part in parts.items() if part})
    payload = {"speeds": args.speeds, "revolutions": args.revolutions, "warmup": args.warmup,
               "replica_seed_offset": REPLICA_SEED, "cases": rows, "summary": summary,
               "python_control": control_rows,
               "wall_seconds": time.perf_counter() - t0}
    atomic_write_text(args.out / "results.json", json.dumps(payload, indent=1))
    lines = ["| case | steady mean / max | pooled mean / max | neighbours mean / max | "
             "nearest steps mean / max | steps mean / max | nearest bed, one record mean / max | "
             "start-ups at identified speeds only mean / max | "
             "two records (default) mean / max | steps tagged mean | "
             "nearest bed, one record tagged mean | two records (default) tagged mean | "
             "replica oracle mean / max | oracle tagged mean | "
             "DEM floor mean / max | DEM floor tagged mean |",
             "|" + "---|" * 16]

    def _line(label, stat):  # stat(key) -> (mean, worst, tagged mean)
        cols = [f"{stat(k)[0]:.3f} / {stat(k)[1]:.3f}" for k in MODELS]
        cols += [f"{stat(k)[2]:.3f}" for k in ("steps", "nearest-bed", "two-records")]
        for k in ("oracle", "dem_floor"):
            mean, worst, tagged = stat(k)
            cols += [f"{mean:.3f} / {worst:.3f}", f"{tagged:.3f}"]
        return f"| {label} | " + " | ".join(cols) + " |"

    for r in rows:
        lines.append(_line(f"{r['name']} (`{r['schedule']}`)", lambda k, r=r: (
            np.mean(_tvs(r, k, "whole_bed_tv")), np.max(_tvs(r, k, "whole_bed_tv")),
            np.mean(_tvs(r, k, "tagged_tv")))))
    labels = [(key, label) for key, _, label in SETS] + [
        ("at_identified_speeds", "the cases at identified speeds only"),
        ("between_identified_speeds", "the cases with a speed between identified ones")]
    for label, part in [("every case", summary)] + [(label, summary[key])
                                                    for key, label in labels if key in summary]:
        lines.append(_line(f"mean / worst over {label}", lambda k, part=part: (
            part[k]["mean"], part[k]["max"], part[k]["tagged_mean"])))
    over = {k: summary[k]["revolutions_over_0.10"] for k in MODELS + ("oracle", "dem_floor")}
    lines.append("| revolutions above 0.10, every case | "
                 + " | ".join(str(over[k]) for k in MODELS)
                 + f" | | | | {over['oracle']} | | {over['dem_floor']} | |")
    atomic_write_text(args.out / "table.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wall time {payload['wall_seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
