"""What is about the paper alone: its Table I as printed, and the design it was computed for.

The toolkit's core is about any design; these numbers exist so that the paper's own runs can be replayed as the
paper did them (the ``table1`` gain formulation) and compared with what this analysis derives.
"""

from __future__ import annotations

import math

import numpy as np

from .spec import Spec

__all__ = ["TABLE1", "TABLE3", "PAPER_Q2_FOR_M_O", "is_paper_design", "table1_B"]

#: Table I of the paper as printed: ΔG and |M⁻¹| (4 digits), with Mo at q2 = π/2.
TABLE1 = {
    "delta_G": [[-0.0159, -0.0119], [-0.0119, 0.4197]],
    "M_inv_abs": [[0.0750, 0.1028], [0.1028, 1.5106]],
}

#: Table III of the paper as printed: INE [rad·s], INU [N·m·s] and the peak control action [N·m] of each
#: controller "under nominal links' masses conditions". The paper does not name the reference; the table is
#: discussed in the paragraph of the first scenario, the circle. Compared with, never tuned to.
TABLE3 = {
    "trajectory": "circle",
    "mass_scale": 0.0,
    "controllers": {
        "proposed": {"INE": 0.0616, "INU": 43.595, "peak": 58.0},
        "componentwise": {"INE": 0.0705, "INU": 96.2046, "peak": 92.0},
        "vector": {"INE": 0.0605, "INU": 4935.51, "peak": 2000.0},
    },
}

#: The paper computes Mo (and G = Mo⁻¹) at q2 = π/2 (Section III, step 2).
PAPER_Q2_FOR_M_O = math.pi / 2

_PAPER_ARM = {"lengths": (1.0, 1.0), "masses": (10.0, 1.0)}
_PAPER_MASS_UNCERTAINTY = (0.27, 0.27)


def is_paper_design(spec: Spec) -> bool:
    """True for the arm and the mass box that Table I was printed for (L = 1 m, M̃ = (10, 1) kg, ±27 %)."""
    return (tuple(spec.arm.lengths) == _PAPER_ARM["lengths"] and tuple(spec.arm.masses) == _PAPER_ARM["masses"]
            and tuple(spec.uncertainty.mass) == _PAPER_MASS_UNCERTAINTY)


def table1_B(M_o_half_pi) -> np.ndarray:
    """B of the paper's design exactly as printed: |ΔG of Table I| · |Mo(π/2)| (no guarantee: 4 printed digits,
    one point of the box)."""
    return np.abs(np.asarray(TABLE1["delta_G"])) @ np.abs(np.asarray(M_o_half_pi, dtype=float))
