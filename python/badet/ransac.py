"""Robust two-view estimation (see docs/ransac.md).

``find_homography(x1, x2, threshold=3.0)`` -> ``(H, mask)`` with ``x2 ~ H x1``;
``find_fundamental(x1, x2, threshold=3.0)`` -> ``(F, mask)`` with ``x2^T F x1 = 0``;
``find_essential(x1, x2, K1, K2=None, threshold=1.0)`` -> ``(E, R, t, mask)`` with
``p2 = R p1 + t`` (``upright=True``: R a rotation about the camera y axis, 3-point solver).
Points are (N, 2) float64 pixel arrays; the model is None when none was found
(``return_stats=True`` adds a dict whose "status" says why). Options are keyword-only; unknown
names raise TypeError and bad values ValueError.
"""

from ._core import ransac as _ransac

find_homography = _ransac.find_homography
find_fundamental = _ransac.find_fundamental
find_essential = _ransac.find_essential

__all__ = ["find_essential", "find_fundamental", "find_homography"]
