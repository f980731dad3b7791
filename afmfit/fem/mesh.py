"""Geometrically graded triangle mesh of the axisymmetric body [0, D] x [-H, 0] (units of r)."""

from __future__ import annotations

import numpy as np


def graded_mesh(D: float, H: float, h_min: float, grading: float, band: tuple[float, float] | None
                = None, band_grading: float | None = None, bulk_grading: float | None = None,
                far_grading: float | None = None, far_radius: float = 2.0):
    """Mesh refined toward the contact centre (rho = 0, z = 0).

    Element diameters follow h(x) = max(h_min, grading * |x|), so the element count grows only
    like log(D / h_min) and huge domains (D/r of 1e6 and more) are cheap. Where `band` =
    (rho_lo, rho_hi) and `band_grading` are given, elements touching the top surface with
    rho in the band are further refined to grading `band_grading` (finer contact resolution).

    D, H: radius and depth of the body; h_min: smallest element diameter; grading: ratio of
    element diameter to distance from the centre at the top surface; bulk_grading (optional, >=
    grading) the ratio straight below the centre, interpolated by the angle; far_grading (optional)
    the ratio at least used farther than far_radius from the centre (beyond any contact).
    Returns a conforming skfem.MeshTri.
    """
    from skfem import MeshTri

    n0 = max(1, int(round(D / H)))
    mesh = MeshTri.init_tensor(np.linspace(0.0, D, n0 + 1), np.linspace(-H, 0.0, 2))
    for _ in range(200):
        pts = mesh.p[:, mesh.t]
        centre = pts.mean(axis=1)
        diam = np.max([np.linalg.norm(pts[:, i] - pts[:, (i + 1) % 3], axis=0)
                       for i in range(3)], axis=0)
        dist = np.maximum(np.hypot(centre[0], centre[1]) - 0.5 * diam, 0.0)
        dist_c = np.hypot(centre[0], centre[1])
        if bulk_grading is not None:  # coarser toward depth: grading at the top, bulk_grading below
            sin_depth = np.clip(-centre[1] / np.maximum(dist_c, 1e-300), 0.0, 1.0)
            ratio = grading + (bulk_grading - grading) * sin_depth
        else:
            ratio = grading
        if far_grading is not None:  # beyond the contact zone the field is smooth: coarser
            far = dist_c > far_radius
            ratio = np.where(far, np.maximum(ratio, far_grading), ratio)
        target = np.maximum(h_min, ratio * dist)
        if band is not None and band_grading is not None:
            near_top = pts[1].max(axis=0) > -1e-12 * H
            in_band = (pts[0].max(axis=0) >= band[0]) & (pts[0].min(axis=0) <= band[1])
            sel = near_top & in_band
            target[sel] = np.minimum(target[sel], np.maximum(h_min, band_grading
                                                               * pts[0][:, sel].min(axis=0)))
        marked = np.nonzero(diam > target * (1.0 + 1e-9))[0]
        if marked.size == 0:
            return mesh
        mesh = mesh.refined(marked)
    raise RuntimeError("mesh grading did not terminate")  # pragma: no cover
