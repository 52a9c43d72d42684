"""AICO's backward messages and controller in square-root (factor) form.

:func:`backward_sqrt` computes what ``aico._backward`` computes (thesis Eqs. 8.22–8.26: the
backward messages β_t = N[x | v_t, V_t] and the controller u_t = o_t + O_t x_t), but it never
forms an information matrix V̄, V* or W, nor the control Hessian M: it carries factors of
them and updates the factors by orthogonal (Householder QR) transformations. The ordinary
recursion pays the full condition numbers of those matrices: on the 4-link balancing benchmark
(H = 10⁻⁵ I, torque-limit weights 10³ switched on for three joints, via-point state weights
10⁴) κ(V̄) reaches 6·10⁶ and κ(M) 7·10⁷, past float32's 1/ε ≈ 1.7·10⁷, and its float32 gains
are off by 10 % at t = 0. A factor has the square root of its Gram matrix's condition number,
and a QR is backward stable (the computed triangular factor is the exact factor of a matrix
within O(ε) of the stacked one), so float32 keeps about half of the exponent the ordinary
recursion loses (Kaminski, Bryson & Schmidt 1971).
Measured on that benchmark's converged linearisation (T = 500, n = 8, m = 4, float64 reference):
float32 gain error at t = 0 is 1.1·10⁻¹ for the ordinary recursion and 9·10⁻³ here, against
3.3·10⁻³ from rounding A and B to float32 alone (the float64 recursion on the rounded data):
what is left is mostly the problem's own sensitivity to its float32 data.

Notation (one step t, n states, m controls; ᵀ transpose; for a PSD matrix P, a *factor* is any
k × n matrix F with FᵀF = P, rectangular or rank-deficient allowed):

  x_{t+1} = A x_t + a + B u_t + Q^½ ξ,  ξ ~ N(0, I),  u_t ~ N[h, Ĥ]   (A = A_t, …, Q = diag(q) ≥ 0)
  V̄ = V_{t+1} + R_{t+1},  v̄ = v_{t+1} + r_{t+1}          the message after the cost φ_{t+1}
  V* = (Q + V̄⁻¹)⁻¹,  w* = (I + V̄Q)⁻¹ v̄,  M = BᵀV*B + Ĥ,  W = V* − V*B M⁻¹ BᵀV*
  o = M⁻¹(Bᵀw* − BᵀV*a + h),  O = −M⁻¹BᵀV*A,  V_t = AᵀWA,  v_t = Aᵀ(w* − V*BM⁻¹(Bᵀw* + h) − Wa)
  F_t = Z_t A_t   the carried factor of V_t (n × n; F_T = 0 for V_T = 0)
  R^½_t, Ĥ^½_t    factors of R_t (eigh, eigenvalues clipped at 0: R may be singular) and of Ĥ_t
                  (upper Cholesky factor, Ĥ ≻ 0 is required: NaN otherwise)

The step as one QR. Stack S = [F_{t+1}; R^½_{t+1}] (2n × n, so SᵀS = V̄) and

  P = ⎡ I       0       0 ⎤  n          P = Θ ⎡ X₁  Y₁ₐ  Y₁ ⎤  (Θ orthonormal columns,
      ⎢ 0       Ĥ^½     0 ⎥  m                ⎢ 0   X    Y  ⎥   the right factor upper
      ⎣ S Q^½   S B     S ⎦  2n               ⎣ 0   0    Z  ⎦   triangular Γ, ``Rf`` in the
                                                                code; blocks n, m, n).

PᵀP = ΓᵀΓ is the Hessian of the exponent of the step,

  ½ξᵀξ + ½uᵀĤu − hᵀu + ½x'ᵀV̄x' − v̄ᵀx',   x' = z + Bu + Q^½ξ,  z = A x_t + a,

in y = (ξ, u, z): PᵀP = [[I + Q^½V̄Q^½, Q^½V̄B, Q^½V̄], [BᵀV̄Q^½, Ĥ + BᵀV̄B, BᵀV̄], [V̄Q^½, V̄B, V̄]],
with linear term ℓ = (Q^½v̄, h + Bᵀv̄, v̄). Integrating ξ and then u out of a Gaussian takes Schur
complements of the Hessian, and the Schur complements of ΓᵀΓ are the Gram matrices of Γ's
trailing blocks. Hence (derived from ΓᵀΓ = PᵀP block by block, and checked to 10⁻⁹ against the
ordinary recursion in the tests):

  X₁ᵀX₁ = I + Q^½V̄Q^½,  Y₁ = X₁⁻ᵀQ^½V̄,  Y₁ₐ = Y₁B
  Y₁ᵀY₁ + ZᵀZ + YᵀY = V̄  ⇒  V̄ − Y₁ᵀY₁ = V̄ − V̄Q^½(I + Q^½V̄Q^½)⁻¹Q^½V̄ = V*   (Woodbury; V̄
      may be singular), i.e. the lower-right (m + n) block after eliminating ξ is
      [[Ĥ + BᵀV*B, BᵀV*], [V*B, V*]] = [[M, BᵀV*], [V*B, V*]]                 (noise folded in)
  XᵀX = M,  Y = X⁻ᵀBᵀV*,  ZᵀZ = V* − YᵀY = V* − V*BM⁻¹BᵀV* = W            (controls integrated out)
  O = −M⁻¹BᵀV*A = −X⁻¹X⁻ᵀBᵀV*A = −X⁻¹(Y A),   V_t = AᵀZᵀZA = F_tᵀF_t,  F_t = Z A

For the vectors, solve the leading (n + m) block of Γᵀd = ℓ (block forward substitution,
one triangular solve; Z, which may be singular, is not used):

  d₁ = X₁⁻ᵀQ^½v̄,   d₂ = X⁻ᵀ(h + Bᵀv̄ − Y₁ₐᵀd₁) = X⁻ᵀ(Bᵀw* + h)
      (push-through: w* = (I + V̄Q)⁻¹v̄ = v̄ − V̄Q^½(I + Q^½V̄Q^½)⁻¹Q^½v̄ = v̄ − Y₁ᵀd₁)
  o = M⁻¹(Bᵀw* + h) − M⁻¹BᵀV*a = X⁻¹(d₂ − Y a)
  v_t = Aᵀ(v̄ − Y₁ᵀd₁ − Yᵀd₂ − Zᵀ(Z a))   (V*BM⁻¹ = YᵀX⁻ᵀ, so Yᵀd₂ = V*BM⁻¹(Bᵀw* + h))

So one QR of a (3n + m) × (2n + m) matrix, two triangular solves (with the leading block and
with X, κ(X) = κ(M)^½) and a few products make a step; the carry (F, v) has a fixed
shape (n × n, n): the QR reduces the 2n-row stack S to the n × n block Z. The vectors v, v̄
are carried in ordinary form (they need not lie in the range of V̄, as a square-root
information vector z with v = Uᵀz would); they enter only through ℓ and the triangular
solves, and M, W, V* are never formed. With Q = 0 the ξ block stays [I; 0; 0] under the QR
(X₁ = ±I, Y₁ = 0): a few wasted flops, no branch on the value of q. The factors' signs from
the QR (rows of Γ may flip) cancel in every formula above (each uses a row block with itself).

Matrix products use ``Precision.HIGHEST``: on a GPU, float32 products default to TF32
(ε ≈ 10⁻³), which would undo the point of the factor form; on the CPU it changes nothing.

References: P. Dyer & S. McReynolds (1969), Extension of square-root filtering to include process
noise, J. Optim. Theory Appl. 3(6) (the noise folded into an information factor by one
orthogonal transformation); P. G. Kaminski, A. E. Bryson & S. F. Schmidt (1971), Discrete
square root filtering: a survey of current techniques, IEEE Trans. Autom. Control 16(6);
G. J. Bierman (1977), Factorization Methods for Discrete Sequential Estimation, Academic Press
(the square-root information filter and smoother).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax
from jax.scipy.linalg import solve_triangular

_mm = partial(jnp.matmul, precision=lax.Precision.HIGHEST)


def psd_factor(P: jax.Array) -> jax.Array:
    """A factor F with FᵀF = P of PSD matrices, from ``eigh`` with negative eigenvalues clipped.

    Unlike a Cholesky factor it exists for singular P (a cost that ignores some states). Not
    for differentiating with respect to P: ``eigh``'s derivative is undefined at repeated
    eigenvalues (a singular P has repeated zeros) and √· has none at 0.

    Args:
      P: (..., n, n) symmetric positive semidefinite (symmetrised before ``eigh``).

    Returns:
      (..., n, n) F = diag(√max(λ, 0)) Eᵀ, with P = E diag(λ) Eᵀ.
    """
    lam, E = jnp.linalg.eigh(0.5 * (P + jnp.swapaxes(P, -1, -2)))
    return jnp.sqrt(jnp.maximum(lam, 0.0))[..., :, None] * jnp.swapaxes(E, -1, -2)


def _check_shapes(**inputs) -> None:
    """``ValueError`` naming the first input of :func:`backward_sqrt` whose shape is off (before
    any conversion to a JAX array, so that a wrong call costs no transfer)."""
    shape = {name: tuple(jnp.shape(value)) for name, value in inputs.items()}
    if len(shape["A"]) != 3 or len(shape["B"]) != 3:
        raise ValueError(f"backward_sqrt: A.shape={shape['A']} and B.shape={shape['B']} must be (T, n, n), (T, n, m)")
    T, n, m = shape["B"]
    expected = {
        "A": (T, n, n),
        "a": (T, n),
        "R": (T + 1, n, n),
        "r": (T + 1, n),
        "H": (T, m, m),
        "h": (T, m),
        "q": (n,),
    }
    for name, want in expected.items():
        if shape[name] != want:
            raise ValueError(f"backward_sqrt: {name}.shape={shape[name]} must be {want} (T={T}, n={n}, m={m})")


def backward_sqrt(A, B, a, R, r, H, h, q):
    """Backward messages and the controller (Eqs. 8.22–8.26) in factor form, t = T − 1 … 0.

    The same maths and returns as ``aico._backward``; see the module docstring for the
    identities. Accurate in float32 where the information matrices are ill-conditioned.

    Args:
      A: (T, n, n) linearised dynamics A_t.
      B: (T, n, m) control matrices B_t.
      a: (T, n) offsets a_t.
      R: (T + 1, n, n) state cost precisions R_t (PSD; singular allowed).
      r: (T + 1, n) state cost linear terms r_t.
      H: (T, m, m) control precisions Ĥ_t (positive definite: their Cholesky factors are used).
      h: (T, m) control linear terms h_t.
      q: (n,) diagonal of the planning noise Q (≥ 0; zero allowed).

    Returns:
      o (T, m), O (T, m, n) the controller u_t = o_t + O_t x_t; V (T + 1, n, n) = F_tᵀF_t and
      v (T + 1, n) the backward messages (V_T = 0, v_T = 0).
    """
    _check_shapes(A=A, B=B, a=a, R=R, r=r, H=H, h=h, q=q)
    A, B, a, R, r, H, h, q = map(jnp.asarray, (A, B, a, R, r, H, h, q))
    _, n, m = B.shape
    k = n + m
    dtype = A.dtype
    # All factors of the inputs before the scan: one batched eigh / Cholesky, not T small ones.
    R_half = psd_factor(R[1:])  # (T, n, n), R^½_{t+1} for step t
    H_half = jnp.swapaxes(jnp.linalg.cholesky(H), -1, -2)  # (T, m, m) upper: Ĥ^½ᵀĤ^½ = Ĥ
    q_half = jnp.sqrt(jnp.maximum(q, 0.0))  # Q^½ = diag(q_half)
    # The rows of P that do not depend on the step's data: [I 0 0] (ξ's prior) and the zero blocks.
    noise_rows = jnp.concatenate([jnp.eye(n, dtype=dtype), jnp.zeros((n, k), dtype)], axis=1)
    zeros_mn = jnp.zeros((m, n), dtype)

    def step(carry, inputs):
        F, v = carry  # F: (n, n) factor of V_{t+1}; v: (n,) v_{t+1}
        A_t, B_t, a_t, H_half_t, h_t, R_half_next, r_next = inputs
        S = jnp.concatenate([F, R_half_next], axis=0)  # (2n, n): SᵀS = V̄
        vbar = v + r_next
        P = jnp.concatenate(
            [
                noise_rows,
                jnp.concatenate([zeros_mn, H_half_t, zeros_mn], axis=1),
                jnp.concatenate([S * q_half[None, :], _mm(S, B_t), S], axis=1),
            ],
            axis=0,
        )  # (3n + m, 2n + m)
        Rf = jnp.linalg.qr(P, mode="r")  # (2n + m, 2n + m) upper triangular, RfᵀRf = PᵀP
        X, Y, Z = Rf[n:k, n:k], Rf[n:k, k:], Rf[k:, k:]
        # (d₁, d₂) = leading block of Rfᵀ d = ℓ; X₁ ⪰ I and X (XᵀX = M ⪰ Ĥ ≻ 0) are invertible.
        ell = jnp.concatenate([q_half * vbar, _mm(B_t.T, vbar) + h_t])
        d = solve_triangular(Rf[:k, :k], ell, trans="T", lower=False)
        # v̄ − Y₁ᵀd₁ − Yᵀd₂ = w* − V*BM⁻¹(Bᵀw* + h), in one product with the stacked [Y₁; Y].
        lam = vbar - _mm(Rf[:k, k:].T, d)
        rhs = jnp.concatenate([(d[n:] - _mm(Y, a_t))[:, None], -_mm(Y, A_t)], axis=1)
        sol = solve_triangular(X, rhs, lower=False)  # X⁻¹[d₂ − Ya, −YA] = [o, O]
        o_t, O_t = sol[:, 0], sol[:, 1:]
        F_t = _mm(Z, A_t)  # factor of V_t = AᵀWA
        v_t = _mm(A_t.T, lam - _mm(Z.T, _mm(Z, a_t)))  # Aᵀ(… − W a), W a = Zᵀ(Z a)
        return (F_t, v_t), (o_t, O_t, F_t, v_t)

    zeros = (jnp.zeros((n, n), dtype), jnp.zeros((n,), dtype))  # F_T = 0 (V_T = 0), v_T = 0
    inputs = (A, B, a, H_half, h, R_half, r[1:])
    _, (o, O, F, v) = lax.scan(step, zeros, inputs, reverse=True)
    V = jnp.einsum("tki,tkj->tij", F, F, precision=lax.Precision.HIGHEST)  # V_t = F_tᵀF_t
    V = jnp.concatenate([V, zeros[0][None]], axis=0)
    v = jnp.concatenate([v, zeros[1][None]], axis=0)
    return o, O, V, v
