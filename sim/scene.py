"""A scene: N equal spherocylinders in a cylinder or a periodic cube.

The scene fixes the container and the aspect ratio ``alpha = (l + 2a) / 2a``
and lets the rod size vary (growth). It computes only what it has: no wall
terms in a periodic box, and no rotational degrees of freedom for spheres
(``alpha == 1``, which uses a plain sphere kernel).

Internally a cylinder has its axis at ``x = y = 0`` and its floor at ``z = 0``
(the rod-table frame); a periodic cube is ``[-S/2, S/2)^2 x [0, S)``.
"""

from __future__ import annotations

import math

import numpy as np

from .energy import rod_energy, sphere_energy
from .neighbours import NeighbourList

__all__ = ["Scene"]


class Scene:
    """Container, rod shape and the energy of a configuration.

    Parameters
    ----------
    n : int
        Number of rods.
    alpha : float
        Aspect ratio, end-to-end length over diameter (1 for spheres).
    radius, height : float, optional
        Cylinder radius and height.
    box : float, optional
        Side of a periodic cube (instead of `radius` and `height`).
    skin : float, optional
        Neighbour-list skin as a fraction of the diameter.
    """

    def __init__(self, n, alpha, *, radius=None, height=None, box=None, skin=0.3,
                 sphere_kernel=None):
        self.n = int(n)
        self.alpha = float(alpha)
        self.periodic = box is not None
        if self.periodic:
            self.box = float(box)
            self.radius, self.height = 0.5 * self.box, self.box
            self.volume = self.box**3
            lo, ext = (-0.5 * self.box, -0.5 * self.box, 0.0), (self.box,) * 3
        else:
            self.box = None
            self.radius, self.height = float(radius), float(height)
            self.volume = math.pi * self.radius**2 * self.height
            lo, ext = (-self.radius, -self.radius, 0.0), (2 * self.radius, 2 * self.radius, self.height)
        self.rotations = self.alpha > 1.0
        # The sphere kernel is the alpha = 1 path; forcing the segment kernel
        # at alpha = 1 is for checking one against the other.
        self.sphere_kernel = (not self.rotations) if sphere_kernel is None else bool(sphere_kernel)
        self.neighbours = NeighbourList(self.periodic, lo, ext, skin=skin)
        self._gx = np.zeros((self.n, 3))
        self._gq = np.zeros((self.n, 3))
        self._contacts = np.zeros(self.n, dtype=np.int64)
        self.evaluations = 0
        self.set_radius(0.0)

    # ------------------------------------------------------------------ size
    @property
    def shape_factor(self) -> float:
        """Rod volume over ``pi a^3``: ``2 (alpha - 1) + 4/3``."""
        return 2.0 * (self.alpha - 1.0) + 4.0 / 3.0

    def rod_radius_for(self, phi: float) -> float:
        """The rod radius ``a`` at which the rods fill `phi` of the container."""
        return (phi * self.volume / (self.n * math.pi * self.shape_factor)) ** (1.0 / 3.0)

    def phi_for(self, a: float) -> float:
        """Packing fraction of the rods at radius `a`."""
        return self.n * math.pi * self.shape_factor * a**3 / self.volume

    def set_radius(self, a: float) -> None:
        """Set the rod radius ``a`` (half length ``h = (alpha - 1) a``)."""
        self.a = float(a)
        self.sigma = 2.0 * self.a
        self.h = (self.alpha - 1.0) * self.a
        self.length = 2.0 * self.h + self.sigma

    def set_phi(self, phi: float) -> None:
        """Set the rod size so that the packing fraction is `phi`."""
        self.set_radius(self.rod_radius_for(phi))

    @property
    def lever(self) -> float:
        """Lever arm of the rotational coordinates: ``max(h, a)`` (:func:`sim.energy.lever_arm`)."""
        return max(self.h, self.a)

    @property
    def phi(self) -> float:
        return self.phi_for(self.a)

    # ---------------------------------------------------------------- energy
    def energy(self, x, u):
        """Energy and gradients of the configuration (`x` may be wrapped in place).

        Returns
        -------
        E : float
        gx : (N, 3) ndarray
            Gradient with respect to the centres.
        gq : (N, 3) ndarray or None
            Tangent gradient with respect to the rotational coordinates (:attr:`lever`; None for spheres).
        """
        nl = self.neighbours
        h = 0.0 if self.sphere_kernel else self.h
        nl.update(x, u, h, self.sigma)
        self.evaluations += 1
        walls = not self.periodic
        if self.sphere_kernel:
            e, self.max_overlap = sphere_energy(x, self.sigma, nl.pi, nl.pj, nl.shift, nl.npairs,
                                                walls, self.radius, self.height, self._gx,
                                                self._contacts)
            return e, self._gx.copy(), None
        e, self.max_overlap = rod_energy(x, u, self.h, self.sigma, nl.pi, nl.pj, nl.shift,
                                         nl.npairs, walls, self.radius, self.height, self._gx,
                                         self._gq, self._contacts)
        return e, self._gx.copy(), (self._gq.copy() if self.rotations else None)

    def contacts(self, x, u):
        """Contacts per rod (pairs and walls) of the configuration."""
        self.energy(x, u)
        return self._contacts.copy()
