"""LIGGGHTS export: the deck carries the scene's numbers, the STL is a closed drum."""

import numpy as np

from drumctl.export import drum_mesh, liggghts_deck
from drumctl.scene import Scene


def test_deck_carries_the_scene():
    s = Scene.paper().updated(run={"rpm": 150.0, "time_step": 2e-5},
                              material={"rolling_friction": 0.004})
    deck = liggghts_deck(s)
    assert "period 0.4" in deck  # 60 / 150 s per revolution
    assert "timestep 2e-05" in deck
    assert "coefficientRollingFriction peratomtypepair 3 " + " ".join(["0.004"] * 9) in deck
    assert "youngsModulus peratomtype 10000000" in deck
    # Both insertion passes together place every particle.
    counts = [int(line.split("particles_in_region")[1].split()[0])
              for line in deck.splitlines() if "particles_in_region" in line]
    assert sum(counts) == 2000
    # Dumps at the sampling rate: 150 rpm -> 20000 steps per revolution, 10 samples.
    assert "dump dmp all custom 2000 " in deck


def test_end_walls_get_their_own_friction():
    s = Scene.paper().updated(drum={"wall_friction": 0.4, "end_wall_friction": 0.1},
                              material={"friction": 0.3})
    deck = liggghts_deck(s)
    line = deck.split("coefficientFriction peratomtypepair 3 ")[1].split("\n")[0]
    mu = np.array([float(v) for v in line.split()]).reshape(3, 3)
    # types: 1 particles, 2 cylinder, 3 end walls; the table is symmetric
    assert mu[0, 0] == 0.3 and mu[0, 1] == mu[1, 0] == 0.4 and mu[0, 2] == mu[2, 0] == 0.1
    assert "file caps.stl type 3" in deck and "n_meshes 2 meshes cad caps" in deck
    assert "move/mesh mesh caps rotate" in deck


def test_mesh_is_a_closed_cylinder():
    cyl = drum_mesh(0.05, 0.017, segments=24, end_walls=False)
    caps = drum_mesh(0.05, 0.017, segments=24, cylinder=False)
    assert cyl.shape == caps.shape == (24 * 2, 3, 3)
    assert np.all((caps[..., 2] == 0.0) | (caps[..., 2] == 0.017))
    tris = np.concatenate([cyl, caps])
    r = np.hypot(tris[..., 0], tris[..., 1])
    on_hull = np.isclose(r, 0.05) | np.isclose(r, 0.0)
    assert on_hull.all()
    # Every edge is shared by exactly two triangles: the surface is closed.
    edges = {}
    for t in np.round(tris, 12):
        for a, b in ((0, 1), (1, 2), (2, 0)):
            key = tuple(sorted((tuple(t[a]), tuple(t[b]))))
            edges[key] = edges.get(key, 0) + 1
    assert set(edges.values()) == {2}


def test_dumps_fall_on_the_revolution_grid():
    for rpm in (40.0, 210.0, 230.0):
        s = Scene.paper().updated(run={"rpm": rpm})  # the default time step: 0.4 of Rayleigh
        deck = liggghts_deck(s)
        dt = float(deck.split("\ntimestep ")[1].split()[0])
        every = int(deck.split("dump dmp all custom ")[1].split()[0])
        assert dt <= s.time_step
        assert abs(every * dt * 10 - 60.0 / rpm) < 1e-12 * 60.0 / rpm * 1e3
        rotate = int(deck.rstrip().splitlines()[-1].split()[1])
        assert rotate == (s.run.warmup_revolutions + s.run.revolutions) * 10 * every


def _deck_seeds(deck):
    """Every number LIGGGHTS takes as a random seed in the deck."""
    seeds = []
    for line in deck.splitlines():
        words = line.split()
        if "seed" in words:
            seeds.append(int(words[words.index("seed") + 1]))
        elif line.startswith(("fix pts ", "fix pdd ")):
            seeds.append(int(words[4]))
    return seeds


def test_run_seed_chooses_the_liggghts_seeds():
    decks = [liggghts_deck(Scene.paper().updated(run={"seed": seed})) for seed in (1, 2, 12345)]
    seeds = [_deck_seeds(deck) for deck in decks]
    for these in seeds:
        assert len(these) == 4 and len(set(these)) == 4
        # LIGGGHTS refuses seeds that are not primes above 10 000
        assert all(n > 10_000 and all(n % k for k in range(2, int(n**0.5) + 1)) for n in these)
    assert not set(seeds[0]) & set(seeds[1]) and not set(seeds[1]) & set(seeds[2])
    assert _deck_seeds(liggghts_deck(Scene.paper().updated(run={"seed": 2}))) == seeds[1]
