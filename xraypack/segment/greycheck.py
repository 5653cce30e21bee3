"""The segmentation's cross-check: phi of the container from the grey values beside the rod table's.

The grey-value phi (:func:`xraypack.analyse.greyphi.grey_phi`) needs no rods:
the calibrated grey values' mean over the container interior. The rod table's
is the rods' volume over the container's. They measure the same material
through different steps (labels, sizes, the rod model), so a gap larger than
:data:`AGREE_SIGMAS` combined standard errors means one of them is wrong. The
grey-value phi's standard error holds the noise and the level fits only; its
systematic error (the calibration model, the clipping correction, the blur
at the wall), :data:`GREY_SYSTEMATIC` on the benchmark volumes
(``benchmarks/bench_grey_phi.py``), is added in quadrature.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike

    from ..rodtable import RodTable
    from .container import Container

__all__ = ["AGREE_SIGMAS", "GREY_SYSTEMATIC", "grey_check"]

#: Combined standard errors within which the two phi agree.
AGREE_SIGMAS = 2.0
#: Systematic error of the grey-value phi (the scatter of its error on the benchmark volumes).
GREY_SYSTEMATIC = 0.003

log = logging.getLogger(__name__)


def _table_phi(table) -> tuple[float, float]:
    """The rod table's phi in its container and its standard error ``sqrt(N var(v)) / V``."""
    phi = float(table.packing_fraction())
    if not table.n:
        return phi, math.nan
    return phi, float(math.sqrt(table.n * np.var(table.volumes())) / table.container_volume)


def grey_check(data: ArrayLike, voxel_size: Sequence[float], container: Container, height: float,
               table: RodTable) -> dict:
    """Grey-value and rod-table phi of the container interior, and whether they agree.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        The scan's grey values.
    voxel_size : (dz, dy, dx) sequence of float
        mm.
    container : Container
        As found (:mod:`.container`): axis, inner radius and floor, mm from the
        volume's corner.
    height : float
        The container height phi refers to (mm above the floor).
    table : RodTable
        The rods found.

    Returns
    -------
    dict
        ``phi_grey``, ``phi_grey_err``, ``phi_table``, ``phi_table_err``,
        ``agree`` (bool) and, when they do not, ``why``; ``rod_level_from_rods``
        (a line) when the rods are too thin for the blur to leave a voxel of
        pure rod (:func:`~xraypack.analyse.greyphi.thin_rods`), so that the
        grey values' rod level is read through the found rods' image; or
        ``skipped`` with the reason.
    """
    from ..analyse.greyphi import grey_phi, thin_rods_of_table
    from ..errors import InputError

    if not (math.isfinite(container.radius) and height > 0):
        return {"skipped": "no container radius or height"}
    try:
        phi_g, err_g, _ = grey_phi(data, voxel_size=voxel_size, container={
            "center_yx": tuple(container.center), "floor": container.floor, "radius": container.radius,
            "height": height}, table=table)
    except InputError as exc:
        return {"skipped": str(exc)}
    phi_t, err_t = _table_phi(table)
    out = {"phi_grey": phi_g, "phi_grey_err": err_g, "phi_table": phi_t, "phi_table_err": err_t}
    tol = AGREE_SIGMAS * math.hypot(err_g, err_t if math.isfinite(err_t) else 0.0, GREY_SYSTEMATIC)
    out["agree"] = bool(abs(phi_g - phi_t) <= tol)
    thin = thin_rods_of_table(table)
    if thin:
        # the rod level then comes from the rods found: the check tests where the material lies, not the level
        out["rod_level_from_rods"] = thin
        log.warning("segment: grey-value check: %s; its rod level is read through the rods' image, so it checks "
                    "where the material lies, not the rod level", thin)
    if not out["agree"]:
        out["why"] = (f"phi of the container from the grey values {phi_g:.4f} +- {err_g:.4f}, from the rods "
                      f"{phi_t:.4f} +- {err_t:.4f}: they differ by more than {AGREE_SIGMAS:g} standard errors "
                      f"(the grey values' systematic {GREY_SYSTEMATIC:g} included)"
                      + ("; the grey values' rod level is read through the rods' image (rods too thin for the "
                         "blur)" if thin else ""))
        log.warning("segment: %s", out["why"])
    return out
