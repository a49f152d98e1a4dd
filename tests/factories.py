"""Factories the tests share: chains of independent walkers, random stochastic matrices, and
random counts (as deeptime's ``tests/markov/factory.py``). Importable from every test folder
(``tests/conftest.py`` puts this folder on the path)."""

import numpy as np

from drumctl.surrogate import SpeedScheduledModel


def simulate_chain(P, n_particles, n_samples, rng, start=None):
    """Cell trajectories of independent walkers under column-stochastic P."""
    n = P.shape[0]
    cum = np.cumsum(P, axis=0)
    x = np.empty((n_samples, n_particles), dtype=np.int64)
    x[0] = rng.integers(0, n, n_particles) if start is None else start
    for t in range(1, n_samples):
        u = rng.random(n_particles)
        x[t] = np.minimum((u[None, :] > cum[:, x[t - 1]]).sum(axis=0), n - 1)
    return x


def random_P(n, rng, power=1.0):
    A = rng.random((n, n)) ** power
    return A / A.sum(axis=0)


N = 12
K = 4
RPMS = [40.0, 100.0, 150.0, 220.0]


def random_counts(rng, n=N, k=K, unvisited=()):
    """Random sparse-ish counts; cells in ``unvisited`` get no data (self-loop in P)."""
    C = rng.integers(0, 30, size=(k, n, n)).astype(float)
    C *= rng.random((k, n, n)) < 0.5
    C[:, np.arange(n), np.arange(n)] += 1.0
    for s, cell in unvisited:
        C[s, :, cell] = 0.0
        C[s, cell, :] = 0.0
    return C


def ref_counts_to_P(C):
    tot = C.sum(axis=1, keepdims=True)
    P = np.where(tot > 0, C / np.where(tot > 0, tot, 1.0), 0.0)
    n = C.shape[1]
    for s in range(C.shape[0]):
        empty = tot[s, 0] == 0
        P[s][:, empty] = np.eye(n)[:, empty]
    return P


def random_surrogate():
    """A surrogate on N cells at the speeds RPMS from random counts; cell 3 unvisited at the
    first speed, cell 5 at the last."""
    rng = np.random.default_rng(1)
    C = random_counts(rng, unvisited=[(0, 3), (3, 5)])
    return SpeedScheduledModel.from_matrices(RPMS, ref_counts_to_P(C), C)


def transport_P(n, rng, shift=3, spread=0.35):
    """A bed-like chain: particles advance around a loop of cells and smear out."""
    P = np.zeros((n, n))
    for j in range(n):
        w = rng.dirichlet(np.ones(5) * 2.0)
        for k, wk in enumerate(w):
            P[(j + shift + k - 2) % n, j] += (1 - spread) * wk
        P[:, j] += spread * rng.dirichlet(np.ones(n) * 0.05)
    return P / P.sum(axis=0)


def speed_model(n=30, seed=0, pad=0):
    """Two speeds on n live cells plus ``pad`` unvisited (isolated self-loop) cells."""
    rng = np.random.default_rng(seed)
    Ps = []
    for shift in (2, 4):
        P = np.eye(n + pad)
        P[:n, :n] = transport_P(n, rng, shift=shift)
        Ps.append(P)
    return SpeedScheduledModel.from_matrices([80.0, 160.0], np.stack(Ps))
