"""Contact network of a packing: the rigid core and its contact number.

A frictionless body with ``f`` degrees of freedom (3 for a sphere, 5 for a
spherocylinder) held by fewer than ``f + 1`` unilateral contacts can move
without closing any of them at first order (``f`` contact normals cannot
positively span R^f), so it carries no load: it is a rattler. Removing the
rattlers can leave their partners with too few contacts in turn; what is left
after removing them repeatedly is the rigid core (the ``(f + 1)``-core of the
contact graph, walls counted as contacts). Jammed packings report the
contact number of the core, without the rattlers, as the jamming literature
does; an empty core says the "jammed" state has no first-order-rigid backbone.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rigid_core"]


def rigid_core(pi, pj, n, *, need, walls=None):
    """Rods left after repeatedly removing every rod with fewer than `need` contacts.

    Parameters
    ----------
    pi, pj : (M,) array_like of int
        The contacting pairs (each pair once).
    n : int
        Number of rods.
    need : int
        Contacts a rod needs to stay (degrees of freedom + 1).
    walls : (n,) array_like of int, optional
        Wall contacts of each rod (they never go away).

    Returns
    -------
    core : (n,) ndarray of bool
        Membership of the rigid core.
    z_core : float
        Mean contacts per core rod, counting only contacts with the core and
        the walls (NaN for an empty core).
    """
    pi = np.asarray(pi, dtype=np.int64)
    pj = np.asarray(pj, dtype=np.int64)
    w = np.zeros(n, dtype=np.int64) if walls is None else np.asarray(walls, dtype=np.int64)
    if pi.shape != pj.shape or w.shape != (n,):
        raise ValueError(f"rigid_core: pi {pi.shape}, pj {pj.shape} and walls {w.shape} do not match n = {n}")
    core = np.ones(n, dtype=bool)
    while True:
        keep = core[pi] & core[pj]
        z = np.bincount(pi[keep], minlength=n) + np.bincount(pj[keep], minlength=n) + w
        stay = core & (z >= need)
        if np.array_equal(stay, core):
            break
        core = stay
    return core, (float(z[core].mean()) if core.any() else float("nan"))
