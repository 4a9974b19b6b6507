import numpy as np

from teletwin.perception.cloud import Cloud
from teletwin.perception.normals import estimate_normals, smallest_eigenvectors


def test_closed_form_eigenvectors_match_eigh() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(2000, 3, 3))
    cov = a @ a.transpose(0, 2, 1)
    cov[:500] *= 1e-8  # the scale of a few-mm neighbourhood, in m²
    cov[500:1000, :, 0] *= 1e-4  # one eigenvalue far below the others: a flat patch
    cov[500:1000, 0, :] *= 1e-4
    ref = np.linalg.eigh(cov)[1][:, :, 0]
    got = smallest_eigenvectors(cov)
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0)
    assert np.min(np.abs(np.einsum("ij,ij->i", got, ref))) > 1 - 1e-9


def test_a_repeated_smallest_eigenvalue_still_gives_an_eigenvector() -> None:
    cov = np.array([np.eye(3), np.diag([1.0, 1.0, 5.0]), np.zeros((3, 3))])
    got = smallest_eigenvectors(cov)
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0)
    assert abs(got[1, 2]) < 1e-12  # in the plane of the two equal (smallest) eigenvalues


def test_knn_normals_of_a_noisy_plane_face_the_sensor() -> None:
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.5, 0.5, size=(20_000, 2))
    p = np.column_stack([xy, 1.0 + 0.2 * xy[:, 0] + 0.0005 * rng.standard_normal(20_000)])
    n_true = np.array([-0.2, 0.0, 1.0]) / np.hypot(0.2, 1.0)
    n, ok = estimate_normals(Cloud.from_points(p), k=50)
    assert np.all(ok)
    assert np.all(n @ n_true < 0)  # flipped toward the origin, which lies below the plane
    ang = np.degrees(np.arccos(np.clip(np.abs(n @ n_true), 0, 1)))
    assert np.median(ang) < 0.5 and np.percentile(ang, 99) < 2.0


def test_compiled_eigenvector_from_a_guess_is_the_closed_forms() -> None:
    # The compiled per-matrix solver starts Newton's method at the Rayleigh quotient of the
    # vector it is given (the previous normal); good, poor, orthogonal or no guess, it must
    # return the closed form's eigenvector.
    from teletwin.perception._compiled import smallest_eigvec

    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.standard_normal((300, 3, 3)))
    lam = np.sort(rng.uniform(0.0, 1.0, (300, 3)), axis=1) * [1e-3, 1.0, 1.0]
    lam[:100, 1] = lam[:100, 0] * 3.0  # nearly repeated smallest two
    cov = np.einsum("nij,nj,nkj->nik", q, lam, q)
    want = smallest_eigenvectors(cov)
    tilt = want + 0.05 * rng.standard_normal(want.shape)
    guesses = {
        "none": np.full((300, 3), np.nan),
        "exact": want,
        "tilted": tilt / np.linalg.norm(tilt, axis=1, keepdims=True),
        "orthogonal": q[:, :, 2],
    }
    for name, g in guesses.items():
        for t in range(300):
            c = cov[t]
            vec = g[t].copy()
            assert smallest_eigvec(c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2], vec)
            assert abs(abs(vec @ want[t]) - 1.0) < 1e-9, (name, t)
