"""The checker's own evaluator of an arm description, in python-flint ``arb`` balls.

Written apart from the producer's model (:mod:`verify.chain` derives M from the Lagrangian in CasADi); this one
builds M from forward kinematics and Jacobians by hand, so that a mistake in either shows up as a disagreement
(both are compared with Pinocchio in the tests). It imports neither CasADi nor the producer.

The planar chain: joint i turns about z, θ_i = q_1 + … + q_i is the absolute angle of link i, u_i = (cos θ_i,
sin θ_i), joint i sits at o_i (o_1 = 0), o_{i+1} = o_i + L_i u_i, the centre of mass of link i at
c_i = o_i + r_i u_i and the payload at the tip o_{n+1}. For a point p of link i, column j ≤ i of its position
Jacobian is (−(p_y − o_jy), p_x − o_jx) (zero for j > i), with p − o_j = Σ_{k=j}^{i−1} L_k u_k + ℓ u_i summed
from joint j (not as a difference of two absolute positions, which would double the width of a ball); the
angular Jacobian of link i is (1, …, 1, 0, …, 0) (i ones). Then

    M(q; π) = Σ_i m_i J_ciᵀJ_ci + I_i J_ωiᵀJ_ωi + m_p J_tipᵀJ_tip = Σ_k π_k Y_k(q),

linear in π = (m_1..m_n, I_1..I_n, m_payload). M does not depend on q_1 (turning the whole arm changes no
distance), so the box functions take q_2..q_n and set q_1 = 0. Over boxes, JᵀJ is evaluated as the Gram matrix
of the columns with u_k·u_l = cos(θ_k − θ_l) (see :meth:`ChainArm.basis`), and ∂Y_k/∂q_v follows from
∂cos(θ_k − θ_l)/∂q_v = −sin(θ_k − θ_l) when q_v lies between links l and k.

Every quantity is an ``arb_mat`` whose entries are balls: evaluated with balls for q and δπ it encloses the
values at *every* real point of the box (ball arithmetic's inclusion property; ``arb_mat.inv`` encloses the
inverse of every matrix in the balls, and raises ZeroDivisionError when it cannot prove them all invertible).
"""

from __future__ import annotations

from flint import arb, arb_mat

__all__ = ["ChainArm", "PARAMETER_KINDS"]

#: the inertial parameters in order: m1..mn, I1..In, m_payload
PARAMETER_KINDS = ("m", "I", "m_payload")


def _perp(v):
    return (-v[1], v[0])


class ChainArm:
    """An n-link planar arm (lengths, centres of mass, nominal masses, inertias, payload) in arb balls.

    Parameters
    ----------
    lengths, coms, masses, inertias : sequence of float
        L_i, r_i, m_i, I_i per link, base to tip.
    payload : float
        m_p at the tip.
    """

    def __init__(self, lengths, coms, masses, inertias, payload: float = 0.0):
        self.n = len(lengths)
        self.L = [arb(float(v)) for v in lengths]
        self.r = [arb(float(v)) for v in coms]
        n = self.n
        self.names = (*(f"m{i + 1}" for i in range(n)), *(f"I{i + 1}" for i in range(n)), "m_payload")
        self.nominal = (*(float(v) for v in masses), *(float(v) for v in inertias), float(payload))

    @classmethod
    def from_spec(cls, spec: dict) -> ChainArm:
        """From the stored spec dict: ``[arm] lengths, masses`` (point masses at the ends) or ``[[arm.link]]``."""
        arm = spec["arm"]
        if "link" in arm:
            links = arm["link"]
            lengths = [k["length"] for k in links]
            coms = [k["length"] if k.get("com") is None else k["com"] for k in links]
            masses = [k["mass"] for k in links]
            inertias = [k.get("inertia", 0.0) for k in links]
        else:
            lengths, masses = arm["lengths"], arm["masses"]
            coms, inertias = lengths, [0.0] * len(lengths)
        return cls(lengths, coms, masses, inertias, arm.get("payload", {}).get("mass", 0.0))

    # ----------------------------------------------------------------------------------------------------------
    # kinematics
    # ----------------------------------------------------------------------------------------------------------
    def angles(self, q) -> list:
        """θ_1..θ_n from q_1..q_n (balls)."""
        theta, t = [], arb(0)
        for v in q:
            t = t + v
            theta.append(t)
        return theta

    def points(self, q) -> tuple[list, list]:
        """(joints o_1..o_{n+1}, centres of mass c_1..c_n) as (x, y) pairs of balls, at q_1..q_n."""
        joints, coms = [(arb(0), arb(0))], []
        for i, th in enumerate(self.angles(q)):
            c, s = th.cos(), th.sin()
            ox, oy = joints[-1]
            coms.append((ox + self.r[i] * c, oy + self.r[i] * s))
            joints.append((ox + self.L[i] * c, oy + self.L[i] * s))
        return joints, coms

    def _levers(self, link: int, lever) -> list[list[tuple]]:
        """Per joint j ≤ link: p − o_j = Σ_{k=j}^{link−1} L_k u_k + lever·u_link as (length, k) terms."""
        return [[(self.L[k], k) for k in range(j, link)] + [(lever, link)] for j in range(link + 1)]

    def jacobian(self, q, link: int, lever) -> arb_mat:
        """J (2×n) of the point at ``lever`` along link ``link`` (0-based), at q_1..q_n; columns j > link are 0."""
        u = [(t.cos(), t.sin()) for t in self.angles(q)]
        cols = []
        for terms in self._levers(link, lever):
            px = sum((a * u[k][0] for a, k in terms), arb(0))
            py = sum((a * u[k][1] for a, k in terms), arb(0))
            cols.append(_perp((px, py)))
        cols += [(arb(0), arb(0))] * (self.n - link - 1)
        return arb_mat([[c[0] for c in cols], [c[1] for c in cols]])

    def basis(self, q_rel, derivatives: bool = False, second: bool = False):
        """Y_k(q) for every parameter (in :attr:`names` order) at q_2..q_n (balls), q_1 = 0.

        Returns ``(Y, dY)`` with dY[v][k] = ∂Y_k/∂q_{v+2} (empty unless ``derivatives``); with ``second`` also
        d2Y[u][v][k] = ∂²Y_k/∂q_{u+2}∂q_{v+2}, as ``(Y, dY, d2Y)``.

        (JᵀJ)_ab is the dot product of columns a and b, (p − o_a)·(p − o_b) (a quarter turn keeps dot products),
        evaluated as Σ ℓ_k ℓ_l u_k·u_l with u_k·u_l = cos(θ_k − θ_l), θ_k − θ_l = q_{l+2} + … + q_{k+1}: the same
        numbers as the product of the two ball matrices at a point, but over a box of q it does not pay for
        cos² + sin² = 1 (the ball product of the two would, and M⁻¹ of such an M is far too wide).
        """
        n = self.n
        d = n - 1 if (derivatives or second) else 0
        q = [arb(0), *q_rel]
        C, S = {}, {}
        for k in range(n):
            for l_ in range(k + 1):
                phi = sum(q[l_ + 1:k + 1], arb(0))
                C[k, l_] = C[l_, k] = arb(1) if k == l_ else phi.cos()
                S[k, l_] = S[l_, k] = arb(0) if k == l_ else phi.sin()

        def gram(levers):
            m = len(levers)
            Y = [[arb(0)] * n for _ in range(n)]
            dY = [[[arb(0)] * n for _ in range(n)] for _ in range(d)]
            d2Y = [[[[arb(0)] * n for _ in range(n)] for _ in range(d)] for _ in range(d if second else 0)]
            for a in range(m):
                for b in range(a + 1):
                    val = arb(0)
                    der = [arb(0)] * d
                    der2 = [[arb(0)] * d for _ in range(d if second else 0)]
                    for x, k in levers[a]:
                        for y, l_ in levers[b]:
                            w = x * y
                            val += w * C[k, l_]
                            lo_, hi_ = min(k, l_), max(k, l_)
                            # cos(θ_hi − θ_lo) depends on q_{v+2} when lo < v+1 ≤ hi: ∂ = −sin(…), ∂² = −cos(…)
                            on = [lo_ < v + 1 <= hi_ for v in range(d)]
                            for v in range(d):
                                if on[v]:
                                    der[v] -= w * S[k, l_]
                                    for u in range(len(der2)):
                                        if on[u]:
                                            der2[u][v] -= w * C[k, l_]
                    Y[a][b] = Y[b][a] = val
                    for v in range(d):
                        dY[v][a][b] = dY[v][b][a] = der[v]
                        for u in range(len(der2)):
                            d2Y[u][v][a][b] = d2Y[u][v][b][a] = der2[u][v]
            return arb_mat(Y), [arb_mat(D) for D in dY], [[arb_mat(D) for D in row] for row in d2Y]

        Y, dY = [], [[] for _ in range(d)]
        d2Y = [[[] for _ in range(d)] for _ in range(d if second else 0)]
        zero = arb_mat(n, n)
        grams = [gram(self._levers(i, self.r[i])) for i in range(n)]  # m_i
        grams += [(arb_mat([[1 if a <= i and b <= i else 0 for b in range(n)] for a in range(n)]),
                   [zero] * d, [[zero] * d for _ in range(len(d2Y))]) for i in range(n)]  # I_i: constant
        grams.append(gram(self._levers(n - 1, self.L[n - 1])))  # m_payload at the tip
        for G, dG, d2G in grams:
            Y.append(G)
            for v in range(d):
                dY[v].append(dG[v])
                for u in range(len(d2Y)):
                    d2Y[u][v].append(d2G[u][v])
        return (Y, dY, d2Y) if second else (Y, dY)

    def mass_matrix(self, q, pi=None) -> arb_mat:
        """M(q; π) at q_1..q_n (balls; only q_2..q_n matter), π in :attr:`names` order (default nominal)."""
        Y, _ = self.basis(list(q)[1:])
        pi = self.nominal if pi is None else pi
        return _combine(pi, Y, self.n)


def _combine(coef, mats, n: int) -> arb_mat:
    """Σ_k coef_k·mats_k (coef floats or balls)."""
    out = arb_mat(n, n)
    for c, A in zip(coef, mats, strict=True):
        if not (isinstance(c, float | int) and c == 0):
            out = out + A * arb(c)
    return out
