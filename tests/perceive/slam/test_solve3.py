"""The 3 x 3 solve of the Gauss-Newton refinement (``_kernels._solve3``) against numpy's."""

import numpy as np

from pacavatar.perceive.slam import _kernels


def test_solve3_agrees_with_numpy_on_damped_normal_equations_and_pivots():
    rng = np.random.default_rng(3)
    for _ in range(500):
        J = rng.normal(size=(40, 3)) * rng.uniform(0.01, 100.0, size=3)
        A = J.T @ J / 40 + np.diag(rng.uniform(1e-6, 1e-2, size=3))
        b = rng.normal(size=3)
        assert np.allclose(_kernels._solve3(A, b), np.linalg.solve(A, b), rtol=1e-9, atol=0.0)
    # a matrix that needs row exchanges (zero leading pivot, then a zero second pivot)
    A = np.array([[0.0, 2.0, 1.0], [0.0, 1.0, 3.0], [4.0, 1.0, 0.0]])
    b = np.array([1.0, 2.0, 3.0])
    assert np.allclose(_kernels._solve3(A, b), np.linalg.solve(A, b), rtol=1e-12)
