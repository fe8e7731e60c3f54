"""The paper's printed closed forms (sections 5-6), as read, with their verdicts.

They assume the symmetric mechanism; a mechanism with per-actuator values enters with
its means (``mm_mean``, ``fo_mean``, ``k_mean``).

The extracted text garbles radicals (NOTES.md). Each function codes the reading
that was checked against the numerical evaluation of Eqs. 1-11 (see
``tests/mechanism/test_closed_forms.py``); ``VERDICTS`` says which agree.
Symbols: ``q = k·size/fo`` (the paper's ``kr/fo``, ``ka/fo``, ``ρ``).
"""

from __future__ import annotations

import math

from cableloop.mechanism.geometry import Mechanism

__all__ = ["omega_max_paper", "fm_max_paper", "natural_frequency_reference_paper", "VERDICTS"]

S2, S3, S5, S6 = math.sqrt(2), math.sqrt(3), math.sqrt(5), math.sqrt(6)

VERDICTS: dict[str, str] = {
    "planar centre omega_max": "agrees, read as √(fo/(mp r))·√(2 + kr/(2fo)(1+√5−2√2)) / ⁴√5 "
                               "(the printed '4√5' is the fourth root of 5)",
    "planar centre fm_max": "DISAGREES: [4/5 + (1/5+√5/5−2√2/5)kr/fo]·mm fo/mp has no static term "
                            "(it gives 0 for mm = 0, where the model gives fs/2 at the slack point)",
    "planar diagonal omega_max": "agrees, read as √(fo/(mp r)·[(1/2+1/(2√3)) + kr/(4fo)(1−√(2/3))])",
    "planar diagonal fm_max": "DISAGREES: fo(1−√3/3)+… gives 1.211 for r=mp=mm=fo=1, k=0; the model "
                              "gives 1.289 = fo/2 + (1/2+1/(2√3))·mm fo/mp",
    "spatial centre omega_max": "agrees, read as √(fo/(mp a)·[3√2/2 + ka/(4fo)(3+√3−3√2)])",
    "spatial centre fm_max": "agrees with |fm| at the turning point, read as "
                             "fo/2·(1+mm/mp)·[1 + ka/(4fo)(√2+√6/3−2)]; for k ≠ 0 the maximum over "
                             "the period can lie before the turning point and be larger (0.2 % here)",
    "spatial diagonal omega_max": "agrees, read as √(fo/(mp a))·√((√(1+λ²)+2λ+(ka/fo)λ(√(1+λ²)−1)) / "
                                  "(2λ√(1+λ²))); it holds for any sign of k, not only ka/fo < 0",
    "spatial diagonal fm_max": "agrees, with ρ = ka/fo",
    "planar reference natural frequency": "agrees as ω² : the printed fo/(2√2 mp r) has units 1/s², "
                                          "the natural frequency is ω = √(fo/(2√2 mp r)) rad/s",
    "spatial reference natural frequency": "DISAGREES dimensionally: the printed a·fo/mp has units m²/s²; "
                                           "the model gives ω = √(fo/(mp a)) rad/s; with the paper's a = 1 "
                                           "the printed value equals ω² (probably fo/(a mp) was meant)",
    "spatial inscribed sphere in the workspace": "FALSE for Eqs. 3-7: the static workspace reaches a/√3 towards "
                                                 "faces and vertices but only ≈0.535a towards the octahedron's "
                                                 "edges; a sphere of radius 0.5a is inside",
}


def _q(m: Mechanism) -> float:
    return m.k_mean * m.size / m.fo_mean


def omega_max_paper(m: Mechanism, direction: str, amplitude: float) -> float | None:
    """Section 5 ``ω_max`` (rad/s) for the paper's cases; None where the paper gives none
    (other amplitudes)."""
    q, base = _q(m), math.sqrt(m.fo_mean / (m.mp * m.size))
    if m.kind == "planar":
        if not math.isclose(amplitude, m.size):
            return None
        if direction == "centre":
            return base * math.sqrt(2 + q / 2 * (1 + S5 - 2 * S2)) / 5 ** 0.25
        return base * math.sqrt((0.5 + 1 / (2 * S3)) + q / 4 * (1 - math.sqrt(2 / 3)))
    if direction == "centre":
        if not math.isclose(amplitude, m.size / S3):
            return None
        return base * math.sqrt(3 * S2 / 2 + q / 4 * (3 + S3 - 3 * S2))
    lam = amplitude / m.size
    l2 = math.sqrt(1 + lam**2)
    return base * math.sqrt((l2 + 2 * lam + q * lam * (l2 - 1)) / (2 * lam * l2))


def fm_max_paper(m: Mechanism, direction: str, amplitude: float) -> float | None:
    """Section 5 maximum actuator force (N) as printed; None where the paper gives none."""
    q, r, fo = _q(m), m.mm_mean / m.mp, m.fo_mean
    if m.kind == "planar":
        if not math.isclose(amplitude, m.size):
            return None
        if direction == "centre":
            return (4 / 5 + (1 / 5 + S5 / 5 - 2 * S2 / 5) * q) * r * fo
        return fo * (1 - S3 / 3) + r * fo * ((0.5 + 1 / (2 * S3)) + q * (0.25 - S2 / (4 * S3)))
    if direction == "centre":
        if not math.isclose(amplitude, m.size / S3):
            return None
        return fo / 2 * (1 + r) * (1 + q / 4 * (S2 + S6 / 3 - 2))
    lam = amplitude / m.size
    l2 = math.sqrt(1 + lam**2)
    return (0.5 + r / 2) * fo + r * lam / l2 * fo * (1 + q / 2 * (l2 - 1))


def natural_frequency_reference_paper(m: Mechanism) -> float:
    """The printed section 6 value at the reference position, as printed
    (planar ``fo/(2√2 mp r)``, spatial ``a fo/mp``): see ``VERDICTS`` for units."""
    if m.kind == "planar":
        return m.fo_mean / (2 * S2 * m.mp * m.size)
    return m.size * m.fo_mean / m.mp
