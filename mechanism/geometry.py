"""Geometry of the planar (2-DOF) and spatial (3-DOF) cable-loop mechanisms.

Paper section 2 and NOTES.md: the planar mechanism has four fixed pulleys at
the corners of a square of side ``2r`` centred on the origin, loop ``i``
running between opposite corners ``A_i`` and ``B_i``; the spatial mechanism has
six pulleys at ``±a`` on each coordinate axis, loop ``i`` using axis ``i``.
The reference position ``p_o`` is the origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from cableloop.errors import ConfigError
from cableloop.mechanism import hull

if TYPE_CHECKING:
    from cableloop.config import MechanismSection, SpringSection

__all__ = ["Mechanism"]


def _arr(v: float | tuple[float, ...]) -> float | np.ndarray:
    return np.array(v) if isinstance(v, tuple) else v


@dataclass(frozen=True, eq=False)
class Mechanism:
    """Fixed geometry, masses and spring law of one mechanism (SI units).

    Attributes:
        kind: ``"planar"`` or ``"spatial"``.
        a, b: pulley positions ``a_i``, ``b_i``, shape ``(n, d)`` (m).
        mp: end-effector mass (kg). mm: mass of each actuator (kg).
        fo: spring preload (N). k: spring stiffness (N/m), any sign.
        size: ``r`` (planar half side) or ``a`` (spatial half diagonal) (m).

    ``mm``, ``fo`` and ``k`` are one number for every actuator/loop or an array with one
    per actuator (a prototype's differ); a uniform array is stored as its number. The
    paper's equations take them per actuator (``mm_i``, ``fo_i``, ``k_i``: the diagonal
    ``Mm``, the per-loop spring law of Eq. 4); the closed forms of section 5-6 assume a
    symmetric mechanism and take the means (``mm_mean`` …).
    """

    kind: str
    a: np.ndarray
    b: np.ndarray
    mp: float
    mm: float | np.ndarray
    fo: float | np.ndarray
    k: float | np.ndarray
    size: float
    p_ref: np.ndarray = field(init=False)
    la0: np.ndarray = field(init=False)
    lb0: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        a = np.asarray(self.a, dtype=float)
        b = np.asarray(self.b, dtype=float)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        for name in ("mm", "fo", "k"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.ndim and v.shape != (a.shape[0],):
                raise ValueError(f"Mechanism.{name}: expected one value or {a.shape[0]}, got shape {v.shape}")
            object.__setattr__(self, name, float(v.flat[0]) if v.ndim == 0 or np.all(v == v.flat[0])
                               else v.copy())
        object.__setattr__(self, "p_ref", np.zeros(a.shape[1]))
        # |P_o A_i|, |P_o B_i|: reference lengths of Eqs. 1-2.
        object.__setattr__(self, "la0", np.linalg.norm(a - self.p_ref, axis=1))
        object.__setattr__(self, "lb0", np.linalg.norm(b - self.p_ref, axis=1))

    def _each(self, v: float | np.ndarray) -> np.ndarray:
        return np.full(self.n, v) if isinstance(v, float) else np.array(v)

    @property
    def mm_i(self) -> np.ndarray:
        """(n,) kg, each actuator's mass (the diagonal of Mm)."""
        return self._each(self.mm)

    @property
    def fo_i(self) -> np.ndarray:
        """(n,) N, each loop's spring preload."""
        return self._each(self.fo)

    @property
    def k_i(self) -> np.ndarray:
        """(n,) N/m, each loop's spring stiffness."""
        return self._each(self.k)

    @property
    def mm_mean(self) -> float:
        return float(np.mean(self.mm))

    @property
    def fo_mean(self) -> float:
        return float(np.mean(self.fo))

    @property
    def k_mean(self) -> float:
        return float(np.mean(self.k))

    @property
    def n(self) -> int:
        """Number of loops (= actuators = DOF)."""
        return int(self.a.shape[0])

    @property
    def d(self) -> int:
        """Dimension of the workspace (2 or 3)."""
        return int(self.a.shape[1])

    # ------------------------------------------------------------------ builders
    @classmethod
    def planar(cls, r: float, mp: float, mm: float | np.ndarray, fo: float | np.ndarray,
               k: float | np.ndarray = 0.0) -> Mechanism:
        """Square of side 2r; loop 1 on the diagonal A1=(r,r)–B1=(-r,-r), loop 2 on
        A2=(-r,r)–B2=(r,-r) (Fig. 3)."""
        a = np.array([[r, r], [-r, r]])
        return cls("planar", a, -a, mp, mm, fo, k, r)

    @classmethod
    def spatial(cls, a: float, mp: float, mm: float | np.ndarray, fo: float | np.ndarray,
                k: float | np.ndarray = 0.0) -> Mechanism:
        """Regular octahedron of half diagonal a: A_i = a·e_i, B_i = -a·e_i (Fig. 4)."""
        pa = a * np.eye(3)
        return cls("spatial", pa, -pa, mp, mm, fo, k, a)

    @classmethod
    def from_sections(cls, m: MechanismSection, s: SpringSection) -> Mechanism:
        """Build from ``[mechanism]``/``[spring]``; raises ConfigError on bad pulleys."""
        n, d = (2, 2) if m.kind == "planar" else (3, 3)
        if (m.pulleys_a is None) != (m.pulleys_b is None):
            raise ConfigError("mechanism.pulleys_a/pulleys_b: give both or neither")
        if m.pulleys_a is None:
            builder = cls.planar if m.kind == "planar" else cls.spatial
            return builder(m.size, m.end_effector_mass, _arr(m.actuator_mass), _arr(s.preload), _arr(s.stiffness))
        for key, pts in (("pulleys_a", m.pulleys_a), ("pulleys_b", m.pulleys_b)):
            assert pts is not None
            if len(pts) != n or any(len(p) != d for p in pts):
                raise ConfigError(
                    f"mechanism.{key}: expected {n} points of {d} coordinates for a "
                    f"{m.kind} mechanism, got {[list(p) for p in pts]}"
                )
        mech = cls(m.kind, np.array(m.pulleys_a), np.array(m.pulleys_b),
                   m.end_effector_mass, _arr(m.actuator_mass), _arr(s.preload), _arr(s.stiffness), m.size)
        mech.check_encloses_reference()
        return mech

    def check_encloses_reference(self) -> None:
        """The reference position must lie strictly inside the pulleys' convex hull
        and ``Sba = Sb - Sa`` must be invertible there (Eq. 10's assumption)."""
        eq = self.hull_facets
        if eq is None:
            raise ConfigError("mechanism.pulleys_a/pulleys_b: pulleys are degenerate "
                              "(collinear/coplanar), expected them to enclose the reference position")
        if (not hull.inside(eq, self.p_ref, -hull.TOL * self.size)
                or np.min(self.la0) < 1e-9 or np.min(self.lb0) < 1e-9):
            raise ConfigError("mechanism.pulleys_a/pulleys_b: pulleys do not enclose the reference "
                              f"position {self.p_ref.tolist()} (expected it strictly inside their convex hull)")
        # Sa, Sb at the reference (columns: unit vectors towards A_i, B_i; kinematics.unit_vectors)
        sa = ((self.a - self.p_ref) / self.la0[:, None]).T
        sb = ((self.b - self.p_ref) / self.lb0[:, None]).T
        if abs(np.linalg.det(sb - sa)) < 1e-6:
            raise ConfigError("mechanism.pulleys_a/pulleys_b: Sb - Sa is singular at the reference "
                              "position (expected loops whose cable directions span the workspace)")

    def contains(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where ``p`` (..., d) is inside the pulleys' convex hull, shrunk by
        ``margin`` (m) along each face normal."""
        eq = self.hull_facets
        if eq is None:
            raise ConfigError("mechanism.pulleys_a/pulleys_b: pulleys are degenerate (collinear/coplanar)")
        return hull.inside(eq, p, margin)

    @cached_property
    def hull_facets(self) -> np.ndarray | None:
        """The pulleys' convex hull as rows ``[unit outward normal, offset]``
        (:func:`cableloop.mechanism.hull.facets`); None if the pulleys are degenerate."""
        return hull.facets(np.vstack([self.a, self.b]))
