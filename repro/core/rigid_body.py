"""Rigid-body pose of a marker set by least squares (the Kabsch fit), frame by frame.

The fit is vectorised over frames: one batched SVD of (T, 3, 3) matrices. scipy's
``Rotation.align_vectors`` solves the same problem for one frame per call, which on a 100 Hz log of
hours means a Python loop of a million calls; the batched SVD does them at once. NaN marks an
occluded marker. Numerical core: numpy and scipy only, no files, no prints.
"""

from __future__ import annotations

import numpy as np

from repro.core import rotations

__all__ = ["rigid_body_fit"]


def rigid_body_fit(markers) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Pose of a rigid marker set in every frame, by least squares (Kabsch), and its fit residual.

    The body frame is the marker layout at the *reference frame*: the first frame with the most
    markers present, axes parallel to the world axes there, origin at the centroid of those
    markers. In frame t the pose (R_t, p_t) minimises sum_k |y_k(t) - (p_t + R_t m_k)|^2 over the
    markers k present in t (m_k: layout coordinates, y_k(t): measured positions); with the
    weighted centroids y_bar, m_bar and H = sum_k (m_k - m_bar)(y_k - y_bar)^T = U S V^T,
    R = V diag(1, 1, det(V U^T)) U^T and p = y_bar - R m_bar. Markers absent at the reference
    frame are not part of the layout.

    Parameters
    ----------
    markers : array_like, shape (M, T, 3)
        Marker positions [m]; NaN where occluded.

    Returns
    -------
    positions : ndarray, shape (T, 3)
        p_t [m]: the layout centroid, also when some markers are occluded; NaN with fewer than 3
        present (or collinear) markers, unless all layout markers are present (then their mean).
    quaternions : ndarray, shape (T, 4)
        R_t as ``(w, x, y, z)``, w >= 0: orientation *relative to the reference frame*; NaN where
        it is not determined (fewer than 3 or collinear markers).
    rms_residual : ndarray, shape (T,)
        sqrt(mean_k |y_k - (p + R m_k)|^2) over the present markers [m]; NaN where no fit.
    n_used : ndarray, shape (T,)
        Layout markers present in each frame.
    reference : int
        Index of the reference frame.
    """
    from scipy.spatial.transform import Rotation

    y_all = np.asarray(markers, dtype=float)
    present_all = np.isfinite(y_all).all(axis=-1)  # (M, T)
    reference = int(np.argmax(present_all.sum(axis=0)))
    use = present_all[:, reference]
    y, present = y_all[use], present_all[use]  # (K, T, 3), (K, T)
    layout = y[:, reference] - y[:, reference].mean(axis=0)  # (K, 3) body coordinates
    w = present.astype(float)
    n = w.sum(axis=0)  # (T,)
    y0 = np.where(present[..., None], y, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        y_bar = np.einsum("kt,kti->ti", w, y0) / n[:, None]
        m_bar = np.einsum("kt,ki->ti", w, layout) / n[:, None]
    mc = layout[:, None, :] - m_bar[None]  # (K, T, 3)
    yc = np.where(present[..., None], y0 - y_bar[None], 0.0)
    h = np.einsum("kt,kti,ktj->tij", w, mc, yc)  # (T, 3, 3)
    ok = n >= 3
    h[~ok] = np.eye(3)  # placeholders; masked below
    u, sv, vt = np.linalg.svd(h)
    v, ut = np.swapaxes(vt, 1, 2), np.swapaxes(u, 1, 2)
    fix = np.ones((len(n), 3))
    fix[:, 2] = np.sign(np.linalg.det(v @ ut))  # -1: the best orthogonal fit is a reflection
    rot = v @ (fix[:, :, None] * ut)
    ok &= sv[:, 1] > 1e-9 * np.maximum(sv[:, 0], 1e-300)  # collinear markers leave a free rotation
    p = y_bar - np.einsum("tij,tj->ti", rot, m_bar)
    fitted = p[None] + np.einsum("tij,kj->kti", rot, layout)
    sq = np.where(present, ((y0 - fitted) ** 2).sum(axis=-1), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(sq.sum(axis=0) / n)
    complete = present.all(axis=0)
    pos = np.where(ok[:, None], p, np.where(complete[:, None], y_bar, np.nan))
    quat = np.full((len(n), 4), np.nan)
    if ok.any():
        quat[ok] = rotations.wxyz_from_xyzw(Rotation.from_matrix(rot[ok]).as_quat())
    return pos, quat, np.where(ok, rms, np.nan), present.sum(axis=0), reference
