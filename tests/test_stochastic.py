"""The ground floor of the Markov code: checks, TV distance, counts -> P, simplex projection."""

import numpy as np
import pytest

from drumctl.errors import ValidationError
from drumctl.stochastic import (
    check_distribution,
    check_stochastic,
    counts_to_P,
    project_columns_to_simplex,
    simplex_projection_tangent,
    tv_distance,
)

from factories import random_counts, ref_counts_to_P


def test_tv_distance_closed_forms_and_axes():
    e0, e1 = np.eye(3)[0], np.eye(3)[1]
    assert tv_distance(e0, e1) == 1.0  # disjoint supports
    assert tv_distance(e0, e0) == 0.0
    assert tv_distance([0.5, 0.5, 0.0], [0.0, 0.5, 0.5]) == pytest.approx(0.5)
    rows = np.array([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(tv_distance(rows, np.tile(e0, (2, 1))), [0.5, 0.0])
    # columns of P[to, from]: axis 0
    P = np.array([[1.0, 0.5], [0.0, 0.5]])
    np.testing.assert_allclose(tv_distance(P, np.eye(2), axis=0), [0.0, 0.5])
    # states (K, n, m) of a simulation: the cells are axis -2
    S = np.zeros((2, 3, 2))
    S[:, 0, :] = 1.0
    T = S.copy()
    T[1, :, 1] = [0.0, 0.0, 1.0]
    np.testing.assert_allclose(tv_distance(S, T), [[0.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValidationError, match="equal shapes"):
        tv_distance(e0, np.ones(2) / 2)


def test_tv_distance_on_hand_made_distributions():
    # disjoint supports: 1; half the mass moved: 0.5; identical: 0
    assert tv_distance([1.0, 0.0, 0.0], [0.0, 0.5, 0.5]) == pytest.approx(1.0)
    assert tv_distance([0.5, 0.5, 0.0, 0.0], [0.5, 0.0, 0.5, 0.0]) == pytest.approx(0.5)
    assert tv_distance([0.25, 0.75], [0.25, 0.75]) == 0.0
    # (K, n): one distance per row; (K, n, m): per row and column, over the cells (axis -2)
    a = np.array([[0.6, 0.4], [1.0, 0.0]])
    b = np.array([[0.4, 0.6], [0.0, 1.0]])
    assert tv_distance(a, b) == pytest.approx([0.2, 1.0])
    A = np.stack([a.T, b.T])  # (2, n=2, m=2)
    B = np.stack([b.T, b.T])
    assert tv_distance(A, B) == pytest.approx(np.array([[0.2, 1.0], [0.0, 0.0]]))
    with pytest.raises(ValidationError, match="equal shapes"):
        tv_distance([1.0, 0.0], [1.0, 0.0, 0.0])

def test_check_stochastic_names_the_bad_column():
    P = np.array([[0.5, 0.2], [0.5, 0.7]])
    with pytest.raises(ValidationError, match="column 1 of P sums to 0.9"):
        check_stochastic(P)
    with pytest.raises(ValidationError, match="< 0"):
        check_stochastic(np.array([[1.1, 0.0], [-0.1, 1.0]]))
    stack = np.stack([np.eye(2), np.eye(2)])
    assert check_stochastic(stack, "Ps").shape == (2, 2, 2)


def test_check_distribution():
    assert check_distribution([0.25, 0.75], 2).dtype == float
    with pytest.raises(ValidationError, match="sums to 0.9"):
        check_distribution([0.2, 0.7], 2)
    assert check_distribution([2.0, 3.0], 2, normalised=False).sum() == 5.0
    with pytest.raises(ValidationError, match=r"\(3,\)"):
        check_distribution([0.5, 0.5], 3)


def test_counts_to_P_by_hand_for_a_matrix_and_a_stack():
    C = np.array([[2.0, 0.0, 0.0], [2.0, 0.0, 3.0], [0.0, 0.0, 1.0]])
    P = counts_to_P(C)
    np.testing.assert_allclose(P[:, 0], [0.5, 0.5, 0.0])
    np.testing.assert_array_equal(P[:, 1], [0.0, 1.0, 0.0])  # no exit seen: self-loop
    np.testing.assert_allclose(P[:, 2], [0.0, 0.75, 0.25])
    stack = counts_to_P(np.stack([C, np.zeros((3, 3))]))
    np.testing.assert_array_equal(stack[1], np.eye(3))
    with pytest.raises(ValidationError, match="negative"):
        counts_to_P(-C)


def test_simplex_projection_tangent_matches_finite_differences():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(5, 7))
    G = rng.normal(size=(5, 7))
    h = 1e-7
    fd = (project_columns_to_simplex(X + h * G) - project_columns_to_simplex(X - h * G)) / (2 * h)
    d = simplex_projection_tangent(project_columns_to_simplex(X), G)
    np.testing.assert_allclose(d, fd, atol=1e-6)
    np.testing.assert_allclose(d.sum(axis=0), 0.0, atol=1e-12)


def test_project_columns_to_simplex_is_nearest_point():
    rng = np.random.default_rng(3)
    V = rng.normal(size=(6, 50)) * 0.7
    X = project_columns_to_simplex(V)
    assert X.min() >= 0
    np.testing.assert_allclose(X.sum(axis=0), 1.0, atol=1e-12)
    # no other point of the simplex is closer
    Y = rng.dirichlet(np.ones(6) * 0.3, size=(50, 200)).transpose(2, 0, 1)  # (6, 50, 200)
    dX = np.linalg.norm(X - V, axis=0)
    dY = np.linalg.norm(Y - V[:, :, None], axis=0)
    assert np.all(dY >= dX[:, None] - 1e-12)
    # a point already on the simplex stays
    Z = rng.dirichlet(np.ones(6), size=5).T
    np.testing.assert_allclose(project_columns_to_simplex(Z), Z, atol=1e-15)


def test_counts_to_P_self_loops_empty_columns():
    C = np.array([[2.0, 0.0], [2.0, 0.0]])
    np.testing.assert_array_equal(counts_to_P(C), [[0.5, 0.0], [0.5, 1.0]])
    stack = random_counts(np.random.default_rng(0), unvisited=[(0, 1), (2, 4)])
    np.testing.assert_array_equal(counts_to_P(stack), ref_counts_to_P(stack))


def test_check_stochastic_tolerances_are_the_documented_ones():
    # entries >= -atol, column sums within atol * (n + 1): n = 3, atol = 1e-8 -> 4e-8
    P = np.eye(3)
    P[0, 0] = 1.0 + 3.9e-8
    assert check_stochastic(P) is not None
    P[0, 0] = 1.0 + 4.1e-8
    with pytest.raises(ValidationError, match="column 0 of P sums to"):
        check_stochastic(P)
    P = np.array([[1.0 + 0.9e-8, 0.0], [-0.9e-8, 1.0]])
    assert check_stochastic(P) is not None
    P = np.array([[1.0 + 1.1e-8, 0.0], [-1.1e-8, 1.0]])
    with pytest.raises(ValidationError, match=r"P\[1, 0\] = -1.1e-08 < 0"):
        check_stochastic(P)
    assert check_stochastic([[1.0]]).shape == (1, 1)  # a single cell is a chain
    for bad in (np.ones((2, 3)) / 2, np.ones(3), np.ones((2, 2, 3)) / 2):
        with pytest.raises(ValidationError, match="square"):
            check_stochastic(bad)


def test_check_distribution_tolerances_and_bad_entries():
    assert check_distribution([0.5 + 0.9e-6, 0.5], 2) is not None
    with pytest.raises(ValidationError, match="sums to 1"):
        check_distribution([0.5 + 1.1e-6, 0.5], 2)
    assert check_distribution([1.0 + 0.9e-6, -0.9e-6], 2) is not None
    with pytest.raises(ValidationError, match="negative or non-finite"):
        check_distribution([1.0 + 1.1e-6, -1.1e-6], 2)
    with pytest.raises(ValidationError, match="negative or non-finite"):
        check_distribution([np.nan, 1.0], 2)
    with pytest.raises(ValidationError, match="sums to 0"):
        check_distribution([0.0, 0.0], 2, normalised=False)
    # of several bad columns the message names the furthest from 1
    with pytest.raises(ValidationError, match="S sums to 0.1;"):
        check_distribution(np.array([[0.05, 1.0], [0.05, 0.5]]), 2)
    with pytest.raises(ValidationError, match=r"\(2, 2, 1\)"):
        check_distribution(np.ones((2, 2, 1)), 2)


def test_counts_to_P_and_projection_refuse_bad_shapes_and_values():
    for bad in (np.ones((2, 3)), np.ones((2, 2, 3)), np.ones(3)):
        with pytest.raises(ValidationError, match="counts has shape"):
            counts_to_P(bad)
    with pytest.raises(ValidationError, match="non-finite"):
        counts_to_P([[1.0, np.inf], [0.0, 1.0]])
    with pytest.raises(ValidationError, match="finite 2-D"):
        project_columns_to_simplex(np.array([[np.nan, 0.0], [1.0, 1.0]]))
    with pytest.raises(ValidationError, match="finite 2-D"):
        project_columns_to_simplex(np.ones(3))


def test_projection_onto_a_face_of_the_simplex_by_hand():
    # column 0: allowed entries 0 and 2 of (0.6, 5.0, 0.6): the face's nearest point (0.5, 0, 0.5)
    # column 1: only entry 1 allowed: (0, 1, 0) whatever the values
    X = np.array([[0.6, 3.0], [5.0, -2.0], [0.6, 0.1]])
    support = np.array([[True, False], [False, True], [True, False]])
    np.testing.assert_allclose(project_columns_to_simplex(X, support),
                               [[0.5, 0.0], [0.0, 1.0], [0.5, 0.0]], atol=1e-15)
    # an allowed entry far below the others still gets what the projection gives it: 0 here
    X = np.array([[2.0], [-3.0], [1.5]])
    np.testing.assert_allclose(project_columns_to_simplex(X, np.ones((3, 1), bool)),
                               [[0.75], [0.0], [0.25]], atol=1e-15)
    with pytest.raises(ValidationError, match="empty column"):
        project_columns_to_simplex(X, np.zeros((3, 1), bool))
    with pytest.raises(ValidationError, match="support has shape"):
        project_columns_to_simplex(X, np.ones((2, 1), bool))


def test_check_stochastic_names_the_bad_matrix_of_a_stack():
    stack = np.stack([np.eye(2), np.array([[0.5, 0.0], [0.4, 1.0]])])
    with pytest.raises(ValidationError, match=r"column 0 of Ps\[1\] sums to 0.9;"):
        check_stochastic(stack, "Ps")


def test_a_support_needs_an_allowed_entry_per_column_not_per_row():
    X = np.array([[0.2, 0.9], [0.7, 0.1], [5.0, 5.0]])
    support = np.array([[True, False], [True, True], [False, False]])  # row 2 allowed nowhere
    np.testing.assert_allclose(project_columns_to_simplex(X, support),
                               [[0.25, 0.0], [0.75, 1.0], [0.0, 0.0]], atol=1e-15)
